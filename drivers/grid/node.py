"""The grid driver's protocol side: acceptance and the control cycle of a suction-grid tool.

Backend-independent, like the cobot node: it drives any object with ``read()``, ``servo(s, ṡ, s̈)``,
``set_suction(cups, on)``, ``suction``, ``fault``, ``clear_fault()``, and ``mark()`` /
``reached(mark)``: whether what was handed over up to a mark has been applied and read back (at
once for the sim grid; a fieldbus backend sends behind the node's back, and a trajectory ends
only once the device shows its last frame and valves, or fails if the link goes first). The commands, the replay
and clock rules, the loop and the fail-safe stops are every moving device's
(``protocol_parts.DeviceNode``); this module says what a grid checks and how it follows strokes.

Fail-safe rules (docs/protocol.md, ``protocol_parts.MotionGate``, the same as the arm's): a missing
heartbeat (past ``safety_timeout_s``), a safety stop or a ``stop`` command latch a protective
stop — every actuator decelerates along the planned profiles with one jerk-limited ramp of the
path clock (so the cups keep their relative shape and the interlinks hold) and holds; valves
keep their state (a held ply is not dropped). Only ``reset`` clears the latch, and only when the
cause is gone. After a *safety* stop the trajectory is kept, held where it stopped: once reset,
``resume`` continues it; a ``stop`` command ends it (aborted).
Trajectories come as JSON or as a binary frame (``core.messages.decode_grid_trajectory``): a long
pass of a large grid is decoded without parsing numbers and checked outside the node's lock, so
the heartbeat path never waits for it.
A trajectory ends only once the device confirms its last frame and valves (``reached``), and the
node waits for that a bounded time (``GRID_CONFIRM_TIMEOUT_S``, or the backend's own
``confirm_timeout_s`` when a slow link needs longer): a controller that stopped confirming fails
the trajectory with the reason and latches a protective stop, which a reset clears only once the
device has confirmed — a step never stays "running" on a device nobody hears from.
A trajectory with ``start_at`` is accepted at once and its clock starts at that UNIX time, so
the grid and the arm can start together.
"""

from __future__ import annotations

import time

import numpy as np

from drapecell.core.bus import Bus
from drapecell.core.draping.grid_model import GridModel
from drapecell.core.limits import GRID_CONFIRM_TIMEOUT_S, GRID_CONTROL_RATE_HZ, GRID_STATE_RATE_HZ, SAFETY_TIMEOUT_S
from drapecell.core.messages import FRAME_ENCODING, GridState, GridTrajectory, decode_grid_trajectory
from drapecell.core.motion.time_scaling import PathClock, clock_limits, sample_at

from ..protocol_parts import DeviceNode
from . import acceptance


class GridNode(DeviceNode):
    kind = "grid"
    encodings = ("json", FRAME_ENCODING)

    def __init__(
        self,
        bus: Bus,
        cell: str,
        name: str,
        grid,
        model: GridModel,
        *,
        safety_timeout_s: float = SAFETY_TIMEOUT_S,
        rate_hz: float = GRID_CONTROL_RATE_HZ,
    ) -> None:
        super().__init__(bus, cell, name, grid, safety_timeout_s=safety_timeout_s, rate_hz=rate_hz, state_rate_hz=GRID_STATE_RATE_HZ)
        self.grid, self.model = grid, model
        self._next_event = 0
        self._end_mark: int | None = None  # the device's mark once the last reference was handed over
        self._end_marked_at = 0.0  # when (monotonic) [s]
        self._unconfirmed: int | None = None  # the mark of a trajectory that failed unconfirmed
        # how long the device may take to confirm a trajectory's end [s] (wall clock)
        self.confirm_timeout_s = float(getattr(grid, "confirm_timeout_s", GRID_CONFIRM_TIMEOUT_S))
        s, _ = grid.read()
        self._hold = s

    # --- a trajectory ----------------------------------------------------------------------
    def _decode(self, payload: bytes) -> GridTrajectory:
        return decode_grid_trajectory(payload)

    def _check(self, message: GridTrajectory, now: tuple) -> tuple[str, tuple | None]:
        s_now, ds_now = now
        reason, traj = acceptance.check(message, self.model, s_now, ds_now)
        if reason:
            return reason, None
        return "", (traj, clock_limits(traj.peak_velocity, traj.max_acceleration, traj.max_jerk))

    def _begin(self, message: GridTrajectory, checked: tuple) -> None:
        traj, limits = checked
        self._clock = PathClock(self.cycle_s, limits, rate=self.heartbeat.speed_scale)
        self._active: acceptance.Accepted | None = traj
        self._next_event = 0
        self._end_mark = None

    def _fail_unconfirmed(self, traj: acceptance.Accepted) -> None:
        """The device never confirmed the trajectory's end: fail it and latch (lock held). The
        node keeps commanding the last reference (what the device was last told: no motion)."""
        reason = (
            f"the grid did not confirm its last frame and valves within {self.confirm_timeout_s:.2f} s "
            "of the trajectory's end (its controller stopped answering?)"
        )
        self._unconfirmed = self._end_mark
        self._hold = traj.stroke[-1].copy()
        self.gate.latch(reason)
        self._finish("failed", reason)

    def _reset_problem(self) -> str:
        if self._unconfirmed is None:
            return ""
        if not self.grid.reached(self._unconfirmed):
            return "cause persists: the grid has still not confirmed the end of its last trajectory"
        self._unconfirmed = None
        return ""

    def _after_reset(self) -> None:
        if self._active is None:  # a fault braked the tool where it was, not at the last reference
            self._hold = self.grid.read()[0]

    # --- the control cycle -----------------------------------------------------------------
    def _step(self) -> None:
        """One control cycle (lock held)."""
        self.gate.watch()
        traj, clock = self._active, self._clock
        zeros = np.zeros_like(self._hold)
        if traj is None:
            self.grid.servo(self._hold, zeros, zeros)
            return
        if traj.start_at is not None and time.time() < traj.start_at and not self.gate.latched:
            self.grid.servo(traj.stroke[0], zeros, zeros)  # accepted, waiting for the common start
            return
        clock.tick(0.0 if self.gate.halted(self.grid.fault) else self.heartbeat.speed_scale)
        s, d1, d2 = sample_at(traj.dt, traj.stroke, traj.velocity, traj.acceleration, clock.s)
        self.grid.servo(s, d1 * clock.rate, d2 * clock.rate**2 + d1 * clock.rate_dot)
        while self._next_event < len(traj.suction) and traj.suction[self._next_event][0] * traj.dt <= clock.s + 1e-9:
            _, cups, on = traj.suction[self._next_event]
            self.grid.set_suction(cups, on)
            self._next_event += 1
        if self.grid.fault:
            self._hold = self.grid.read()[0]
            self._finish("failed", f"fault: {self.grid.fault}")
        elif clock.s >= traj.duration - 1e-9:
            if self._end_mark is None:
                self._end_mark, self._end_marked_at = self.grid.mark(), time.monotonic()
            if self.grid.reached(self._end_mark):  # else the last frame and valves are still on their way
                self._hold = traj.stroke[-1].copy()
                self._finish("succeeded", "")
            elif time.monotonic() - self._end_marked_at > self.confirm_timeout_s:
                self._fail_unconfirmed(traj)
        else:
            self._settle(s)

    def _state_reason(self, mode: str) -> str:
        if mode == "running" and self._active.start_at is not None and time.time() < self._active.start_at:
            return f"waiting to start at {self._active.start_at:.3f}"
        return super()._state_reason(mode)

    def _state(self, mode: str, header: dict) -> GridState:
        s, ds = self.grid.read()
        return GridState(
            rows=self.model.rows,
            cols=self.model.cols,
            stroke=s.tolist(),
            velocity=ds.tolist(),
            suction=[bool(x) for x in self.grid.suction],
            **header,
        )
