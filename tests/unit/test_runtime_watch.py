"""A runtime's child ends when the runtime's liveliness token goes and stays gone, not when it
comes back within the grace (a runtime held off the CPU past its lease)."""

from __future__ import annotations

import threading
import time

from drapecell.core.processes import RuntimeWatch


def test_a_token_that_stays_gone_ends_the_child_and_one_back_within_the_grace_does_not(bus):
    key = "drapecell/sim/alive/runtime/test-run"
    token = bus.token(key)
    gone = threading.Event()
    reasons: list[str] = []
    watch = RuntimeWatch(bus, key, lambda reason: (reasons.append(reason), gone.set()), grace_s=0.5)
    try:
        deadline = time.monotonic() + 5.0
        while not watch._seen and time.monotonic() < deadline:
            threading.Event().wait(0.01)  # polling the watch's own view (zenoh delivers on its thread)
        assert watch._seen
        token.close()
        token = bus.token(key)  # back at once: a stall, not a death
        assert not gone.wait(1.0) and not watch.gone
        began = time.monotonic()
        token.close()
        assert gone.wait(5.0) and watch.gone
        assert time.monotonic() - began >= 0.5 - 0.05  # it waited the grace
        assert "vanished" in reasons[0] and key in reasons[0] and len(reasons) == 1
    finally:
        token.close()
        watch.close()
