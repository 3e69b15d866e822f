"""The grid tool's cell proxy: send a GridTrajectory, insist on its Ack, follow its Progress.

Like the cobot proxy, it honours ``control`` (pause → the driver's path stop, abort → stop) and
notices a driver that vanishes or falls silent. Sending and following are separate so a skill
can start the grid and the arm together (``send`` with ``start_at``, then the arm, then
``follow``). A Cell keeps one proxy per name (``Cell.grid(name)``) and closes it with itself.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from .device_follow import Outcome, follow, hold_while_paused, send_trajectory
from .device_proxy import DeviceProxy
from .errors import DriverError
from .messages import FRAME_ENCODING, GridState, GridTrajectory, GridTrajectoryFrame, SuctionEvent, encode_grid_trajectory_frame
from .skill import Control, Status


class GridProxy(DeviceProxy):
    kind = "grid"
    State = GridState

    def wait_state(self, predicate: Callable[[GridState], bool] = lambda s: True, timeout_s: float = 5.0, after_seq: int = -1) -> GridState:
        """The first state newer than ``after_seq`` that satisfies ``predicate`` (DriverError on timeout)."""
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while self.state is None or self.state.seq <= after_seq or not predicate(self.state):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise DriverError(
                        f"grid {self.name!r}: no matching state within {timeout_s:.1f} s (last: "
                        f"{self.state.mode + ' ' + self.state.reason if self.state else 'none'})"
                    )
                self._changed.wait(min(left, 0.1))
            return self.state

    def send(
        self,
        message: GridTrajectory,
        control: Control | None = None,
        on_status: Callable[..., None] = lambda status, reason="": None,
    ) -> str | None:
        """Send a trajectory; returns once the driver accepted it (DriverError when refused). As a
        binary frame to a driver whose last state lists ``f64le``, as JSON to any other. With
        ``control``, an idle grid latched by a safety stop waits for the cell to clear
        (``device_follow.send_trajectory``); returns the abort reason if the run stopped meanwhile."""
        encodings = self.state.encodings if self.state is not None else ["json"]
        return send_trajectory(self, self._key("execute"), grid_payload(message, encodings), message.id, control, on_status)

    def follow(self, trajectory_id: str, control: Control, on_status: Callable[..., None] = lambda status, reason="": None) -> Outcome:
        """Wait for ``trajectory_id`` to end, honouring ``control`` (``device_follow.follow``)."""
        return follow(self, trajectory_id, control, on_status)

    def execute(
        self, message: GridTrajectory, control: Control, on_status: Callable[..., None] = lambda status, reason="": None
    ) -> Outcome:
        stopped = hold_while_paused(self, control, on_status)
        if stopped:
            return Outcome(Status.ABORTED, stopped)
        stopped = self.send(message, None if message.start_at is not None else control, on_status)
        if stopped:
            return Outcome(Status.ABORTED, stopped)
        on_status(Status.RUNNING)
        return self.follow(message.id, control, on_status)


def grid_message(
    trajectory_id: str,
    rows: int,
    cols: int,
    dt: float,
    stroke: np.ndarray,
    suction: list[tuple[int, list[int], bool]],
    max_dq: np.ndarray,
    max_ddq: np.ndarray,
    max_dddq: np.ndarray,
    start_at: float | None = None,
) -> GridTrajectory:
    """The wire form of a planned grid trajectory (strokes K × rows·cols, suction (sample, cups, on))."""
    return GridTrajectory(
        id=trajectory_id,
        rows=rows,
        cols=cols,
        dt=dt,
        stroke=np.asarray(stroke).tolist(),
        suction=[SuctionEvent(at=int(at), cups=[int(c) for c in cups], on=bool(on)) for at, cups, on in suction],
        max_dq=np.asarray(max_dq).tolist(),
        max_ddq=np.asarray(max_ddq).tolist(),
        max_dddq=np.asarray(max_dddq).tolist(),
        start_at=start_at,
    )


def grid_payload(message: GridTrajectory, encodings: list[str]) -> GridTrajectory | bytes:
    """What to send on a grid's ``execute``: a binary frame (the same fields, ``t`` now) to a driver
    that lists ``f64le`` in its state's ``encodings`` (no number parsing there), JSON to any other."""
    if FRAME_ENCODING not in encodings:
        return message
    try:
        stroke = np.asarray(message.stroke, dtype=float)
    except (TypeError, ValueError):  # ragged: as JSON, so the driver names the problem
        return message
    if stroke.ndim != 2 or stroke.shape[0] < 1 or stroke.shape[1] != message.rows * message.cols:
        return message  # likewise: the driver's refusal says what is wrong with the shape
    header = GridTrajectoryFrame(  # stamped now, as it is sent (turning a long list into an array takes a while)
        id=message.id,
        rows=message.rows,
        cols=message.cols,
        dt=message.dt,
        samples=int(stroke.shape[0]),
        suction=message.suction,
        max_dq=message.max_dq,
        max_ddq=message.max_ddq,
        max_dddq=message.max_dddq,
        start_at=message.start_at,
    )
    return encode_grid_trajectory_frame(header, stroke)
