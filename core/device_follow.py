"""Sending a trajectory to a device driver and following it to its end: one copy for arm and grid.

Both kinds of device obey the same fail-safe contract (``drivers.protocol_parts.MotionGate``),
so the runtime's side of it is written once too: a refusal only because an idle device latched
on a heartbeat gap that is over is reset once and sent again; a trajectory held by a safety
stop is reset and resumed once the monitor has said "go" for ``RESUME_AFTER_CLEAR_S``; a pause
request pauses it on its path; an abort stops it; a driver that vanishes or falls silent ends it.

A proxy passed here has ``cell``, ``name``, ``kind`` ("cobot" or "grid"), ``_changed`` (a
Condition), ``_progress`` (id → Progress), ``_state_at``, ``held_reason``, ``reset()``,
``stop(reason)`` and ``_command(leaf, reason)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

from .errors import DriverError
from .limits import COMMAND_ACK_TIMEOUT_S, RESUME_AFTER_CLEAR_S
from .messages import Command, Message
from .skill import Control, Status

SILENCE_LIMIT_S = 2.0  # a driver that publishes nothing for this long while executing has failed
WAIT_SLICE_S = 0.02  # how often a waiting proxy re-checks control requests
TERMINAL = {"succeeded": Status.SUCCEEDED, "aborted": Status.ABORTED, "failed": Status.FAILED}


@dataclass
class Outcome:
    status: Status
    reason: str = ""
    index: int = 0
    total: int = 0


def send_command(cell, key: str, device: str, leaf: str, reason: str = "") -> None:
    """A stop/reset/pause/resume query that must be acknowledged; DriverError names the device and,
    when the device has vanished, says so rather than reporting a timeout."""
    try:
        ack = cell.bus.command(key, Command(reason=reason), COMMAND_ACK_TIMEOUT_S)
    except Exception as exc:  # BusError or zenoh's own: the command did not get through
        raise DriverError(cell.lost() or f"{device} {leaf}: {exc}") from exc
    if not ack.accepted:
        raise DriverError(f"{device} refused {leaf}: {ack.reason}")


def refused_for_a_gap_that_is_over(cell, refusal: str) -> bool:
    """True when a trajectory was refused only because the device latched on a heartbeat gap and
    the monitor is alive and saying go again: the one latch a proxy clears on its own, once.

    Judged from the refusal, not from the device's last state: that may be a few ms older than
    the latch (a gap just before the command). A device still holding a trajectory is refused
    again after the reset (busy), and the driver refuses the reset while the cause persists.
    Every kind of device: an idle grid latched by the gap an arm rode through (both see the same
    heartbeat) must not fail the next motion where the arm would not.
    """
    return "latched" in refusal and "heartbeat missing" in refusal and not cell.safety_problem()


def label(proxy) -> str:
    return f"{proxy.kind} {proxy.name!r}"


def latched_by_a_safety_stop(refusal: str) -> bool:
    """True when a device refused because the monitor's stop latched it (a person came too close),
    as opposed to an operator's stop, a fault or a heartbeat gap."""
    return "protective stop latched (safety stop" in refusal


def send_trajectory(
    proxy,
    key: str,
    message: Message,
    trajectory_id: str,
    control: Control | None = None,
    on_status: Callable[..., None] = lambda status, reason="": None,
) -> str | None:
    """Send a trajectory; returns once the driver accepted it (DriverError when refused).

    A device latched only by a heartbeat gap that is over is reset once and sent again. With
    ``control``, a device latched by a safety stop while it stood idle between two trajectories
    (a person walked in) holds the run here, as a stop during a trajectory holds that trajectory:
    once the monitor has said "go" for ``RESUME_AFTER_CLEAR_S`` the latch is reset and the
    trajectory sent; an abort meanwhile returns its reason (nothing was sent). Without
    ``control`` (a start synchronised with another device at a set time) it is refused.
    """
    gap_reset = False
    while True:
        try:
            ack = proxy.cell.bus.command(key, message, COMMAND_ACK_TIMEOUT_S)
        except Exception as exc:
            raise DriverError(proxy.cell.lost() or f"{label(proxy)} execute: {exc}") from exc
        if ack.accepted:
            return None
        if not gap_reset and refused_for_a_gap_that_is_over(proxy.cell, ack.reason):
            # latched by a heartbeat gap that is over: the reset the runtime gives an idle latch
            # before a step, then the trajectory again
            gap_reset = True
            proxy.reset()
            continue
        if control is None or not latched_by_a_safety_stop(ack.reason):
            raise DriverError(f"{label(proxy)} rejected trajectory {trajectory_id}: {ack.reason}")
        proxy.held_reason = ack.reason
        on_status(Status.PAUSED, ack.reason)
        stopped = reset_once_clear(proxy, control)
        if stopped:
            return stopped


class ClearFor:
    """Whether the monitor has said "go" for ``RESUME_AFTER_CLEAR_S`` without a break: when a
    device latched by a safety stop (held on its path, or standing idle) is reset."""

    def __init__(self, cell) -> None:
        self.cell = cell
        self.since: float | None = None

    def restart(self) -> None:
        self.since = None

    def long_enough(self) -> bool:
        if self.cell.safety_problem():
            self.since = None
            return False
        now = time.monotonic()
        if self.since is None:
            self.since = now
        return now - self.since >= RESUME_AFTER_CLEAR_S


def not_clear_yet(exc: DriverError) -> bool:
    """A reset or resume refused only because the driver has not yet seen what the monitor says
    (try again later), as opposed to a refusal that is the answer."""
    return any(word in str(exc) for word in ("cause persists", "safety", "still stopping"))


def reset_once_clear(proxy, control: Control) -> str | None:
    """Wait until the cell has been clear for a while (``ClearFor``), then reset the idle device's
    latch. Returns the abort reason if the run was stopped first; DriverError when a device
    vanished."""
    clear = ClearFor(proxy.cell)
    while not control.abort_reason:
        lost = proxy.cell.lost()
        if lost:
            raise DriverError(lost)
        if clear.long_enough():
            try:
                proxy.reset()
                return None
            except DriverError as exc:
                if not not_clear_yet(exc):
                    raise
        control.wait_for_change(WAIT_SLICE_S)
    return control.abort_reason


def try_reset_and_resume(proxy) -> bool:
    """Reset the latch and resume the held trajectory; False if the driver still sees a cause."""
    try:
        proxy._command("reset")
        proxy._command("resume")
    except DriverError as exc:
        if not_clear_yet(exc):
            return False  # the driver has not yet seen what the monitor says; try again later
        raise
    return True


def resume_after_pause(proxy) -> None:
    """Resume a trajectory paused on request; a heartbeat gap that latched it while it stood
    paused, and is over, is reset first (the person asked to go on; the gap was not theirs)."""
    try:
        proxy._command("resume")
    except DriverError as exc:
        if not refused_for_a_gap_that_is_over(proxy.cell, str(exc)):
            raise
        proxy._command("reset")
        proxy._command("resume")


def hold_while_paused(proxy, control: Control, on_status: Callable[..., None] = lambda status, reason="": None) -> str | None:
    """Before a trajectory is sent: a pause asked for between two trajectories (the last one ended
    as the request came) holds the next one here until resume; the device has nothing to run and
    stands still. Returns the abort reason when the run was stopped meanwhile (nothing is sent)."""
    if control.pause_requested and not control.abort_reason:
        on_status(Status.PAUSED, "paused on request")
        while control.pause_requested and not control.abort_reason and not proxy.cell.lost():
            control.wait_for_change(WAIT_SLICE_S * 10)
    return control.abort_reason


def follow(proxy, trajectory_id: str, control: Control, on_status: Callable[..., None] = lambda status, reason="": None) -> Outcome:
    """Wait for an accepted trajectory to end, honouring ``control``; returns how it ended.

    A pause that reaches the driver after the trajectory ended ("nothing is executing") holds the
    next one instead (``hold_while_paused``); a resume refused because a safety stop latched the
    paused device (a person walked in meanwhile) waits, as any safety stop does, until the monitor
    has said "go" for a while, then resets and resumes."""
    stop_sent = pause_sent = paused = held = pause_missed = False
    clear = ClearFor(proxy.cell)
    seen_seq = -1
    last_heard = time.monotonic()
    cell = proxy.cell
    while True:
        with proxy._changed:
            progress = proxy._progress.get(trajectory_id)
            heard = max(proxy._state_at, last_heard)
        if progress is not None and progress.status in TERMINAL:
            return Outcome(TERMINAL[progress.status], progress.reason, progress.index, progress.total)
        lost = cell.lost()
        if lost:
            return Outcome(Status.FAILED, lost)
        if time.monotonic() - heard > SILENCE_LIMIT_S:
            return Outcome(Status.FAILED, f"{label(proxy)} fell silent for {SILENCE_LIMIT_S:.0f} s")
        if control.abort_reason and not stop_sent:
            proxy.stop(control.abort_reason)
            stop_sent = True
        elif stop_sent:
            pass  # waiting for the driver to report the abort
        elif held:
            # held by a safety stop: reset and resume once the monitor has said "go" for a while
            if clear.long_enough() and try_reset_and_resume(proxy):
                held = False
                seen_seq = progress.seq if progress is not None else seen_seq
                on_status(Status.RUNNING)
        elif control.pause_requested and not pause_sent and not pause_missed:
            try:
                proxy._command("pause", "pause requested")
                pause_sent = True
            except DriverError as exc:
                if "nothing is executing" not in str(exc):
                    raise
                pause_missed = True  # the trajectory ended first: its end report is on its way
        elif pause_sent and not control.pause_requested:
            try:
                resume_after_pause(proxy)
            except DriverError as exc:
                if not latched_by_a_safety_stop(str(exc)):
                    raise
                # a safety stop latched the paused device: held until the cell is clear
                pause_sent = paused = False
                held = True
                clear.restart()
                proxy.held_reason = str(exc)
                on_status(Status.PAUSED, str(exc))
                continue
            pause_sent = False
            seen_seq = progress.seq if progress is not None else seen_seq
            if paused:
                paused = False
                on_status(Status.RUNNING)
        fresh = progress is not None and progress.seq > seen_seq  # not the report from before a resume
        if fresh and progress.status == "paused" and not stop_sent:
            if pause_sent and not paused:
                paused = True  # the device really stands still on its path now
                on_status(Status.PAUSED, "paused on request")
            elif not pause_sent and not held and progress.reason != "paused on request":
                held = True  # a safety stop interrupted the trajectory
                clear.restart()
                proxy.held_reason = progress.reason
                on_status(Status.PAUSED, progress.reason)
        with proxy._changed:
            proxy._changed.wait(WAIT_SLICE_S)
