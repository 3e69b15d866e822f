"""A STAND-IN safety heartbeat, used until the real safety monitor lands (issue 8).

It publishes ``SafetyState`` at 100 Hz saying "clear, full speed" and holds the monitor's
liveliness token, so the fail-safe chain (drivers stop when it goes silent; the runtime refuses
motion without it) is real and tested, but it DETECTS NOTHING: no person detection, no speed
and separation monitoring. Its reason field says so in every message.
"""

from __future__ import annotations

import threading
import time

from .bus import Bus
from .limits import HEARTBEAT_RATE_HZ
from .messages import SafetyState, alive_key, safety_state_key

STAND_IN_REASON = "stand-in heartbeat: no safety monitor, nothing is detected"


def serve_stand_in(bus: Bus, cell: str, stop: threading.Event, rate_hz: float = HEARTBEAT_RATE_HZ) -> None:
    publisher = bus.publisher(safety_state_key(cell))
    token = bus.token(alive_key(cell, "safety", "monitor"))
    period = 1.0 / rate_hz
    seq = 0
    next_at = time.perf_counter()
    try:
        while not stop.is_set():
            seq += 1
            publisher.put(SafetyState(seq=seq, speed_scale=1.0, stop=False, zone="clear", min_distance=None,
                                      separation_required=0.0, reason=STAND_IN_REASON))
            next_at += period
            stop.wait(max(0.0, next_at - time.perf_counter()))
    finally:
        token.close()
        publisher.close()
