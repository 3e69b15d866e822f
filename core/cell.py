"""Cell proxies: how the runtime and skills talk to drivers without knowing zenoh or processes.

A proxy sends a command, insists on its Ack, then follows the driver's Progress until the
trajectory ends, while honouring ``control`` (pause → the driver's path stop, abort → stop)
and noticing a driver that vanishes (its liveliness token goes, or it falls silent). That is
written once for every kind of device (``core.device_follow``); this module holds the cell's
view and the arm's proxy, ``core.cell_grid`` the grid tool's.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from .bus import Bus
from .device_follow import Outcome, follow, hold_while_paused, send_trajectory
from .device_proxy import DeviceProxy
from .errors import DriverError, MessageError
from .limits import SAFETY_TIMEOUT_S
from .messages import (
    FRAME_ENCODING,
    CobotState,
    JointTrajectory,
    JointTrajectoryFrame,
    SafetyState,
    alive_key,
    alive_prefix,
    decode,
    encode_trajectory_frame,
    safety_state_key,
)
from .motion.trajectory import Trajectory
from .skill import Control, Status


def to_message(traj: Trajectory, start_at: float | None = None) -> JointTrajectory:
    return JointTrajectory(
        start_at=start_at,
        id=traj.id,
        joint_names=list(traj.joint_names),
        dt=traj.dt,
        q=traj.q.tolist(),
        dq=traj.dq.tolist(),
        ddq=traj.ddq.tolist(),
        max_dq=traj.limits.max_velocity.tolist(),
        max_ddq=traj.limits.max_acceleration.tolist(),
        max_dddq=traj.limits.max_jerk.tolist(),
        actions=traj.actions,
    )


def trajectory_payload(traj: Trajectory, start_at: float | None, encodings: list[str]) -> JointTrajectory | bytes:
    """What to send on ``execute``: a binary frame to a driver that lists ``f64le`` in its state's
    ``encodings`` (no number formatting here, no parsing there), JSON to any other."""
    if FRAME_ENCODING not in encodings:
        return to_message(traj, start_at)
    header = JointTrajectoryFrame(
        start_at=start_at,
        id=traj.id,
        joint_names=list(traj.joint_names),
        dt=traj.dt,
        samples=traj.samples,
        max_dq=traj.limits.max_velocity.tolist(),
        max_ddq=traj.limits.max_acceleration.tolist(),
        max_dddq=traj.limits.max_jerk.tolist(),
        actions=traj.actions,
    )
    return encode_trajectory_frame(header, traj.q, traj.dq, traj.ddq)


class Cell:
    """The live view of a cell: liveliness of every device, the safety heartbeat, device proxies."""

    def __init__(self, bus: Bus, cell_id: str) -> None:
        self.bus, self.id = bus, cell_id
        self._changed = threading.Condition()
        self._alive: set[str] = set()
        self._lost: dict[str, str] = {}
        self._heartbeat: SafetyState | None = None
        self._heartbeat_at: float | None = None
        self._cobots: dict[str, CobotProxy] = {}
        self._grids: dict[str, object] = {}  # core.cell_grid.GridProxy by name
        self.safety_listeners: list[Callable[[SafetyState], None]] = []
        self._handles = [
            bus.watch_alive(alive_prefix(cell_id), self._on_alive),
            bus.subscribe(safety_state_key(cell_id), self._on_safety),
        ]

    # --- liveliness ------------------------------------------------------------------------
    def _on_alive(self, key: str, alive: bool) -> None:
        with self._changed:
            if alive:
                self._alive.add(key)
                self._lost.pop(key, None)
            elif key in self._alive:
                self._alive.discard(key)
                self._lost[key] = f"{key.split('/alive/', 1)[-1]} vanished (its liveliness token was withdrawn or its lease expired)"
            self._changed.notify_all()

    def wait_alive(self, keys: list[str], timeout_s: float, is_failed: Callable[[], str] = lambda: "") -> None:
        """Block until every key in ``keys`` has a liveliness token; DriverError on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                missing = [k for k in keys if k not in self._alive]
                if not missing:
                    return
                failure = is_failed()
                if failure:
                    raise DriverError(failure)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriverError(f"no liveliness from {', '.join(missing)} within {timeout_s:.0f} s")
                self._changed.wait(min(left, 0.1))

    def lost(self) -> str:
        """Why some device vanished ('' while all are there)."""
        with self._changed:
            return next(iter(self._lost.values()), "")

    # --- safety heartbeat ------------------------------------------------------------------
    def _on_safety(self, _key: str, payload: bytes) -> None:
        try:
            state = decode(SafetyState, payload)
        except MessageError:
            return
        for listener in self.safety_listeners:
            listener(state)
        with self._changed:
            self._heartbeat, self._heartbeat_at = state, time.monotonic()
            self._changed.notify_all()

    def safety_problem(self, timeout_s: float = SAFETY_TIMEOUT_S) -> str:
        """'' when the monitor is alive and its heartbeat fresh and not stopping; else why not."""
        with self._changed:
            if alive_key(self.id, "safety", "monitor") not in self._alive:
                return "the safety monitor is not alive"
            if self._heartbeat_at is None:
                return "no safety heartbeat yet"
            age = time.monotonic() - self._heartbeat_at
            if age > timeout_s:
                return f"the safety heartbeat is {age:.3f} s old"
            if self._heartbeat.stop:
                return f"the safety monitor says stop: {self._heartbeat.reason}"
            return ""

    def wait_safety(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while (problem := self.safety_problem()) and time.monotonic() < deadline:
                self._changed.wait(0.05)
        if problem:
            raise DriverError(f"motion refused: {problem}")

    # --- devices ---------------------------------------------------------------------------
    def cobot(self, name: str) -> "CobotProxy":
        if name not in self._cobots:
            self._cobots[name] = CobotProxy(self, name)
        return self._cobots[name]

    def grid(self, name: str):
        """The proxy of grid-tool driver ``name`` (``core.cell_grid.GridProxy``)."""
        if name not in self._grids:
            from .cell_grid import GridProxy

            self._grids[name] = GridProxy(self, name)
        return self._grids[name]

    def stop_all(self, reason: str) -> list[str]:
        """Send ``stop`` to every known arm and grid tool; returns the ones that did not acknowledge."""
        failed = []
        for proxy in [*self._cobots.values(), *self._grids.values()]:
            try:
                proxy.stop(reason)
            except DriverError as exc:
                failed.append(f"{proxy.name}: {exc}")
        return failed

    def close(self) -> None:
        for proxy in [*self._cobots.values(), *self._grids.values()]:
            proxy.close()
        for handle in self._handles:
            handle.close()


class CobotProxy(DeviceProxy):
    kind = "cobot"
    State = CobotState

    def __init__(self, cell: Cell, name: str) -> None:
        super().__init__(cell, name, cell._changed)

    def wait_state(self, timeout_s: float = 5.0) -> CobotState:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.state is None:
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriverError(f"cobot {self.name!r}: no state within {timeout_s:.0f} s")
                self._changed.wait(left)
            return self.state

    def execute(
        self,
        traj: Trajectory,
        control: Control,
        on_status: Callable[..., None] = lambda status, reason="": None,
        start_at: float | None = None,
    ) -> Outcome:
        """Run ``traj`` to its end (or to a stop); returns how it ended. Raises DriverError when refused.
        With ``start_at`` (UNIX s) the driver holds it until then, to start with another device."""
        if start_at is None:  # a synchronised start is held by whoever set its time, for both devices
            stopped = hold_while_paused(self, control, on_status)
            if stopped:
                return Outcome(Status.ABORTED, stopped, 0, len(traj.q))
        encodings = self.state.encodings if self.state is not None else ["json"]
        stopped = send_trajectory(
            self,
            self._key("execute"),
            trajectory_payload(traj, start_at, encodings),
            traj.id,
            control if start_at is None else None,  # a synchronised start cannot wait
            on_status,
        )
        if stopped:
            return Outcome(Status.ABORTED, stopped, 0, len(traj.q))
        on_status(Status.RUNNING)  # accepted: the arm is moving it now
        return follow(self, traj.id, control, on_status)


def execute_trajectories(plan, cell: Cell, control: Control, on_done: Callable[[Any], None] | None = None):
    """Run a plan's trajectories in order on its arm: the ``execute`` most skills need.

    ``on_done(trajectory)`` is called as each trajectory has been run to its end (from the
    step's thread, before the next starts: hand heavy work to a thread of your own, as the
    executed motion's judgement does). Returns a ``StepResult``; the arm is left standing still
    on every path (a refusal happens before motion, an abort or failure ends in the driver's own
    stop).
    """
    from .skill import StepResult

    arm = cell.cobot(plan.device)
    started = time.monotonic()
    done = 0
    for traj in plan.trajectories:
        if control.abort_reason:
            return StepResult(Status.ABORTED, control.abort_reason, done, time.monotonic() - started)
        outcome = arm.execute(traj, control, control.status_listener)
        if outcome.status is not Status.SUCCEEDED:
            return StepResult(
                outcome.status,
                outcome.reason,
                done,
                time.monotonic() - started,
                {"stopped_at_sample": outcome.index, "of_samples": outcome.total},
            )
        done += 1
        if on_done is not None:
            on_done(traj)
    return StepResult(Status.SUCCEEDED, "", done, time.monotonic() - started)
