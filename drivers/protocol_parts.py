"""Pieces every driver node shares: the safety-heartbeat watch, command decoding, loop pacing.

Each kind of device has its own node (what it executes differs), but the fail-safe rules
around it are one contract (PROTOCOL.md), so they are written once, here.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from drapecell.core.errors import MessageError
from drapecell.core.messages import Command, SafetyState, decode


class HeartbeatWatch:
    """The safety heartbeat as a driver sees it: the last ``SafetyState`` and when it arrived.

    Not thread-safe on its own: the node calls it under the node's lock.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.state: SafetyState | None = None
        self.arrived: float | None = None  # monotonic

    @property
    def seen(self) -> bool:
        return self.arrived is not None

    @property
    def speed_scale(self) -> float:
        return 0.0 if self.state is None else self.state.speed_scale

    def receive(self, payload: bytes) -> SafetyState | None:
        """Take a publication; a malformed one is no heartbeat (the timeout will stop the device)."""
        try:
            state = decode(SafetyState, payload)
        except MessageError:
            return None
        self.state, self.arrived = state, time.monotonic()
        return state

    def problem(self, now: float) -> str:
        """'' while the heartbeat is fresh and says go; otherwise why the device must not move."""
        if self.arrived is None:
            return "no safety heartbeat received yet"
        age = now - self.arrived
        if age > self.timeout_s:
            return f"safety heartbeat missing for {age:.3f} s (timeout {self.timeout_s:.3f} s)"
        if self.state.stop:
            return f"safety stop: {self.state.reason or self.state.zone}"
        return ""


def decode_command(payload: bytes) -> Command | None:
    """The payload of stop/reset/pause/resume: empty means a plain command; None if malformed."""
    if not payload:
        return Command()
    try:
        return decode(Command, payload)
    except MessageError:
        return None


def run_paced(period_s: float, cycle: Callable[[int], None], running: Callable[[], bool],
              lateness: Callable[[float], None] = lambda s: None) -> None:
    """Call ``cycle(tick)`` every ``period_s`` until ``running()`` is false, recording how late each
    tick started; after a long stall (a suspended process) it resynchronises instead of bursting."""
    tick = 0
    next_at = time.perf_counter()
    while running():
        started = time.perf_counter()
        lateness(started - next_at)
        cycle(tick)
        tick += 1
        next_at += period_s
        delay = next_at - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        elif delay < -20 * period_s:
            next_at = time.perf_counter()
