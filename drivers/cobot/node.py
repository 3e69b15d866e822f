"""The cobot driver's protocol side: acceptance and the control cycle of an arm.

Backend-independent: it drives any object with ``joint_names``, ``read()``, ``servo(q, dq, ddq)``,
``fault`` and ``clear_fault()`` (the sim arm, or a real arm's servo interface). The commands,
the replay and clock rules, the loop and the fail-safe stops are every moving device's
(``protocol_parts.DeviceNode``); this module says what an arm checks and how it follows a path.

Fail-safe rules (docs/protocol.md): a missing heartbeat (past ``safety_timeout_s``), a safety stop
or a ``stop`` command latch a protective stop — the arm decelerates along its path with a
jerk-limited ramp of the path clock and holds; only ``reset`` clears the latch, and only when
the cause is gone. After a *safety* stop the interrupted trajectory is kept, held at its stop
point: once reset, ``resume`` continues it from there (``stop`` or a new ``execute`` after
``stop`` discards it). A ``stop`` command ends the trajectory (aborted).

Trajectories come as JSON or as a binary frame (``core.messages.decode_joint_trajectory``); a
200 s trajectory at 2 ms is decoded without parsing numbers and checked outside the node's lock,
so the heartbeat path never waits for it.
"""

from __future__ import annotations

import time

import numpy as np

from drapecell.core.bus import Bus
from drapecell.core.limits import COBOT_CONTROL_RATE_HZ, COBOT_STATE_RATE_HZ, SAFETY_TIMEOUT_S
from drapecell.core.messages import FRAME_ENCODING, CobotState, JointTrajectory, decode_joint_trajectory
from drapecell.core.motion.time_scaling import PathClock, clock_limits, sample_at
from drapecell.core.motion.trajectory import Trajectory
from drapecell.core.robot import RobotModel, pose_to_wire

from ..protocol_parts import DeviceNode
from . import acceptance


class CobotNode(DeviceNode):
    kind = "cobot"
    encodings = ("json", FRAME_ENCODING)

    def __init__(
        self,
        bus: Bus,
        cell: str,
        name: str,
        arm,
        robot: RobotModel,
        *,
        safety_timeout_s: float = SAFETY_TIMEOUT_S,
        rate_hz: float = COBOT_CONTROL_RATE_HZ,
        sim_speed: int = 1,
    ) -> None:
        # ``rate_hz``: the backend's servo rate (the sim arm integrates at COBOT_CONTROL_RATE_HZ)
        super().__init__(
            bus,
            cell,
            name,
            arm,
            safety_timeout_s=safety_timeout_s,
            rate_hz=rate_hz,
            state_rate_hz=COBOT_STATE_RATE_HZ,
            cycles_per_tick=sim_speed,
        )
        self.arm, self.robot = arm, robot
        self.sim_speed = self.cycles_per_tick
        self._start_at: float | None = None  # UNIX time the active trajectory starts (None: at once)
        q, _ = arm.read()
        self._hold = q
        self._ref = (q.copy(), np.zeros_like(q), np.zeros_like(q))

    def _warm(self) -> None:
        super()._warm()
        pose_to_wire(self.robot.fk(self._hold))

    # --- a trajectory ----------------------------------------------------------------------
    def _decode(self, payload: bytes) -> JointTrajectory:
        return decode_joint_trajectory(payload)

    def _check(self, message: JointTrajectory, now: tuple) -> tuple[str, tuple | None]:
        q_now, dq_now = now
        reason, traj = acceptance.check(message, self.robot.limits, q_now, dq_now)
        if reason:
            return reason, None
        return "", (traj, clock_limits(np.max(np.abs(traj.dq), axis=0), traj.limits.max_acceleration, traj.limits.max_jerk))

    def _begin(self, message: JointTrajectory, checked: tuple) -> None:
        traj, limits = checked
        self._clock = PathClock(self.cycle_s, limits, rate=self.heartbeat.speed_scale)  # one control period a tick
        self._active: Trajectory | None = traj
        self._start_at = message.start_at

    def _after_reset(self) -> None:
        if self._active is None:  # a fault braked the arm where it was, not at the last reference
            self._hold = self.arm.read()[0]

    # --- the control cycle -----------------------------------------------------------------
    def _step(self) -> None:
        """One control cycle (lock held)."""
        self.gate.watch()
        if self._active is None:
            self.arm.servo(self._hold, np.zeros_like(self._hold), np.zeros_like(self._hold))
            return
        traj, clock = self._active, self._clock
        if self._start_at is not None and time.time() < self._start_at and not self.gate.latched:
            self.arm.servo(traj.q[0], np.zeros_like(self._hold), np.zeros_like(self._hold))  # waiting for the common start
            return
        scale = 0.0 if self.gate.halted(self.arm.fault) else self.heartbeat.speed_scale
        clock.tick(scale)
        q, d1, d2 = sample_at(traj.dt, traj.q, traj.dq, traj.ddq, clock.s)
        self._ref = (q, d1 * clock.rate, d2 * clock.rate**2 + d1 * clock.rate_dot)
        self.arm.servo(*self._ref)
        if self.arm.fault:
            self._finish("failed", f"fault: {self.arm.fault}")
        elif clock.s >= traj.duration - 1e-9:
            self._hold = traj.q[-1].copy()
            self._finish("succeeded", "")
        else:
            self._settle(q)

    def _state(self, mode: str, header: dict) -> CobotState:
        q, dq = self.arm.read()
        return CobotState(
            joint_names=list(self.arm.joint_names), q=q.tolist(), dq=dq.tolist(), tcp=pose_to_wire(self.robot.fk(q)), **header
        )
