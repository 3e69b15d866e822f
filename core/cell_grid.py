"""The grid tool's cell proxy: send a GridTrajectory, insist on its Ack, follow its Progress.

Like the cobot proxy, it honours ``control`` (pause → the driver's path stop, abort → stop) and
notices a driver that vanishes or falls silent. Sending and following are separate so a skill
can start the grid and the arm together (``send`` with ``start_at``, then the arm, then
``follow``). A Cell keeps one proxy per name (``Cell.grid(name)``) and closes it with itself.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from .device_follow import Outcome, follow, label, send_command, send_trajectory
from .errors import DriverError, MessageError
from .messages import GridState, GridTrajectory, Progress, SuctionEvent, alive_key, decode, device_key
from .skill import Control, Status


class GridProxy:
    kind = "grid"

    def __init__(self, cell, name: str) -> None:
        self.cell, self.name = cell, name
        self.held_reason = ""  # why the last safety stop held a trajectory
        self._changed = threading.Condition()
        self.state: GridState | None = None
        self._state_at = 0.0
        self._progress: dict[str, Progress] = {}
        self._by_trajectory: dict[str, list[GridState]] = {}
        self._handles = [
            cell.bus.subscribe(self._key("state"), self._on_state),
            cell.bus.subscribe(self._key("progress"), self._on_progress),
        ]

    def _key(self, leaf: str) -> str:
        return device_key(self.cell.id, "grid", self.name, leaf)

    @property
    def alive_key(self) -> str:
        return alive_key(self.cell.id, "grid", self.name)

    def _on_state(self, _key: str, payload: bytes) -> None:
        try:
            state = decode(GridState, payload)
        except MessageError:
            return
        with self._changed:
            if state.trajectory_id:
                self._by_trajectory.setdefault(state.trajectory_id, []).append(state)
            self.state, self._state_at = state, time.monotonic()
            self._changed.notify_all()

    def _on_progress(self, _key: str, payload: bytes) -> None:
        try:
            progress = decode(Progress, payload)
        except MessageError:
            return
        with self._changed:
            self._progress[progress.id] = progress
            self._changed.notify_all()

    def states_of(self, trajectory_id: str) -> list[GridState]:
        """The states received while the grid executed ``trajectory_id``."""
        with self._changed:
            return list(self._by_trajectory.get(trajectory_id, []))

    def wait_state(self, predicate: Callable[[GridState], bool] = lambda s: True, timeout_s: float = 5.0,
                   after_seq: int = -1) -> GridState:
        """The first state newer than ``after_seq`` that satisfies ``predicate`` (DriverError on timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.state is None or self.state.seq <= after_seq or not predicate(self.state):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriverError(f"grid {self.name!r}: no matching state within {timeout_s:.1f} s (last: "
                                      f"{self.state.mode + ' ' + self.state.reason if self.state else 'none'})")
                self._changed.wait(min(left, 0.1))
            return self.state

    # --- commands --------------------------------------------------------------------------
    def _command(self, leaf: str, reason: str = "") -> None:
        send_command(self.cell, self._key(leaf), label(self), leaf, reason)

    def stop(self, reason: str) -> None:
        self._command("stop", reason)

    def reset(self) -> None:
        self._command("reset")

    def send(self, message: GridTrajectory) -> None:
        """Send a trajectory; returns once the driver accepted it (DriverError when refused)."""
        send_trajectory(self, self._key("execute"), message, message.id)

    def follow(self, trajectory_id: str, control: Control,
               on_status: Callable[..., None] = lambda status, reason="": None) -> Outcome:
        """Wait for ``trajectory_id`` to end, honouring ``control`` (``device_follow.follow``)."""
        return follow(self, trajectory_id, control, on_status)

    def execute(self, message: GridTrajectory, control: Control,
                on_status: Callable[..., None] = lambda status, reason="": None) -> Outcome:
        self.send(message)
        on_status(Status.RUNNING)
        return self.follow(message.id, control, on_status)

    def close(self) -> None:
        for handle in self._handles:
            handle.close()


def grid_message(trajectory_id: str, rows: int, cols: int, dt: float, stroke: np.ndarray,
                 suction: list[tuple[int, list[int], bool]], max_dq: np.ndarray, max_ddq: np.ndarray,
                 max_dddq: np.ndarray, start_at: float | None = None) -> GridTrajectory:
    """The wire form of a planned grid trajectory (strokes K × rows·cols, suction (sample, cups, on))."""
    return GridTrajectory(
        id=trajectory_id, rows=rows, cols=cols, dt=dt, stroke=np.asarray(stroke).tolist(),
        suction=[SuctionEvent(at=int(at), cups=[int(c) for c in cups], on=bool(on)) for at, cups, on in suction],
        max_dq=np.asarray(max_dq).tolist(), max_ddq=np.asarray(max_ddq).tolist(), max_dddq=np.asarray(max_dddq).tolist(),
        start_at=start_at,
    )

