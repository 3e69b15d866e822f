"""Pieces every driver node shares: the safety-heartbeat watch, the fail-safe gate, command
decoding, loop pacing.

Each kind of device has its own node (what it executes differs), but the fail-safe rules
around it are one contract (docs/protocol.md), so they are written once, here.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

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


@dataclass
class MotionGate:
    """Whether a device may move and why not: the latch, pause and hold rules of the wire protocol (docs/protocol.md).

    A *safety* stop (the heartbeat missing, or the monitor saying stop) latches and holds the
    trajectory where the jerk-limited ramp brought it to rest: after ``reset`` (only once the
    cause is gone) a ``resume`` continues it from there, so a fail-safe stop costs a pause, not the
    step. A ``stop`` command latches too but ends the trajectory (aborted). Arm and grid obey the
    same rules; before they were written once per driver and the grid ended every stop aborted.
    Not thread-safe on its own: the node calls it under the node's lock.
    """

    heartbeat: HeartbeatWatch
    device: str  # "arm" or "grid", for the refusals a person reads
    latched: str = ""  # why a protective stop is latched ('' = not latched)
    by_command: bool = False  # a stop command discards the trajectory; a safety stop holds it
    pause_requested: bool = False  # on request, or held after a safety stop until resumed
    paused_reported: bool = False  # the device stands still on its path and has said so

    def latch(self, reason: str, *, by_command: bool = False) -> None:
        if not self.latched:
            self.latched = reason
        self.by_command = self.by_command or by_command

    def stop_requested(self, command: Command | None) -> None:
        """A ``stop`` command (its payload decoded, None if malformed: a stop is never refused)."""
        self.latch(f"stop requested{': ' + command.reason if command and command.reason else ''}", by_command=True)

    def watch(self) -> None:
        """Each control cycle: a heartbeat gap latches (once a heartbeat was ever seen)."""
        cause = self.heartbeat.problem(time.monotonic())
        if cause and self.heartbeat.seen:
            self.latch(cause)

    def on_safety(self, state: SafetyState | None) -> bool:
        """A heartbeat arrived; True when it latched a stop just now (tell everyone at once)."""
        if state is not None and state.stop and not self.latched:
            self.latch(f"safety stop: {state.reason or state.zone}")
            return True
        return False

    def started(self) -> None:
        """A new trajectory was accepted."""
        self.pause_requested = self.paused_reported = False

    def halted(self, fault: str) -> bool:
        """Whether the path clock ramps down this cycle."""
        return bool(self.latched) or self.pause_requested or bool(fault)

    def busy_reason(self, fault: str, active_id: str | None) -> str:
        """Why a new trajectory is refused now ('' = it may be checked)."""
        if fault:
            return f"fault: {fault}; reset first"
        if self.latched:
            return f"protective stop latched ({self.latched}); reset first"
        if active_id is not None:
            held = " is held at a stop; resume it or stop it" if self.pause_requested else " is executing"
            return f"busy: trajectory {active_id}{held}"
        return self.heartbeat.problem(time.monotonic())

    def reset(self, active: bool, stopped: bool) -> str:
        """Clear the latch; the refusal ('' = cleared). A held trajectory then waits for resume."""
        if active and not stopped:
            return f"still stopping; reset when the {self.device} stands still"
        cause = self.heartbeat.problem(time.monotonic())
        if cause:
            return f"cause persists: {cause}"
        self.latched, self.by_command = "", False
        if active:
            self.pause_requested = True
        return ""

    def pause(self, active: bool) -> str:
        if not active:
            return "nothing is executing"
        self.pause_requested = True
        return ""

    def resume(self, active: bool) -> str:
        if self.latched:
            return f"protective stop latched ({self.latched}); reset first"
        if not active or not self.pause_requested:
            return "not paused"
        cause = self.heartbeat.problem(time.monotonic())
        if cause:
            return cause
        self.pause_requested = self.paused_reported = False
        return ""

    def settle(self, stopped: bool) -> str:
        """After a cycle that did not end the trajectory: 'aborted' (a stop command brought it to
        rest), 'held' (a safety stop or a pause just did: report it once), or ''."""
        if stopped and self.latched and self.by_command:
            return "aborted"
        if stopped and (self.latched or self.pause_requested) and not self.paused_reported:
            self.paused_reported = True
            return "held"
        return ""

    @property
    def held_reason(self) -> str:
        return self.latched or ("paused on request" if self.paused_reported else "")

    def mode(self, fault: str, active: bool, stopped: bool) -> str:
        if fault:
            return "fault"
        if active:
            if self.latched:
                return "protective_stop" if stopped else "stopping"
            return "paused" if self.paused_reported else "running"
        return "protective_stop" if self.latched else "idle"

    def state_reason(self, mode: str, fault: str) -> str:
        if mode == "fault":
            return fault
        if mode in ("stopping", "protective_stop"):
            return self.latched
        if mode == "paused":
            return "paused on request"
        if not self.heartbeat.seen:
            return "waiting for the safety heartbeat"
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
