"""The path clock: how far along a trajectory a driver is, and how fast time runs on it.

A driver never leaves the planned path to slow down or stop: it scales time. ``s`` is the
trajectory time reached, ``ṡ`` the rate (1 = as planned, the safety speed scale below that,
0 = stopped on the path). ``ṡ`` follows its target through a jerk-limited ruckig profile in
velocity control, so speed-scale changes and stops are smooth in every joint:
  dq = q'(s)·ṡ,   ddq = q''(s)·ṡ² + q'(s)·s̈.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, OutputParameter, Result, Ruckig

from ..limits import STOP_TIME_S

MAX_CLOCK_ACCELERATION = 20.0  # [1/s]: cap for a trajectory that barely moves
MAX_CLOCK_JERK = 400.0  # [1/s²]
CLOCK_BUDGET_SHARE = 0.5  # share of each joint's acceleration (jerk) limit a clock change may use
# A stop from rate 1 takes 1/a + a/j; with a ≥ 2/STOP_TIME_S and j ≥ 10·a it ends within about
# 0.55·STOP_TIME_S. Fast trajectories may then decelerate harder than their planned collaborative
# limits (up to the actuators'): a stop is allowed to be firmer than the planned motion.
MIN_STOP_ACCELERATION = 2.0 / STOP_TIME_S


@dataclass(frozen=True)
class ClockLimits:
    max_acceleration: float  # s̈ bound [1/s]
    max_jerk: float  # s⃛ bound [1/s²]


def clock_limits(peak_velocity: np.ndarray, max_acceleration: np.ndarray, max_jerk: np.ndarray) -> ClockLimits:
    """Bounds on s̈ and s⃛ such that the term q'(s)·s̈ (resp. q'(s)·s⃛) uses at most half of each
    joint's acceleration (jerk) limit at the trajectory's peak joint speeds — but never so low that
    a stop would take longer than STOP_TIME_S."""
    peak = np.maximum(np.abs(peak_velocity), 1e-9)
    acc = float(np.clip(np.min(CLOCK_BUDGET_SHARE * max_acceleration / peak), MIN_STOP_ACCELERATION, MAX_CLOCK_ACCELERATION))
    jerk = float(np.clip(np.min(CLOCK_BUDGET_SHARE * max_jerk / peak), 10.0 * acc, MAX_CLOCK_JERK))
    return ClockLimits(acc, jerk)


class PathClock:
    """s(t) with a jerk-limited rate; one ``tick`` per control cycle."""

    def __init__(self, cycle_s: float, limits: ClockLimits, rate: float = 0.0) -> None:
        self.cycle_s = cycle_s
        self._otg = Ruckig(1, cycle_s)
        self._inp = InputParameter(1)
        self._out = OutputParameter(1)
        self._inp.control_interface = ControlInterface.Velocity
        self._inp.current_position = [0.0]
        self._inp.current_velocity = [rate]
        self._inp.current_acceleration = [0.0]
        self._inp.target_velocity = [rate]
        self._inp.target_acceleration = [0.0]
        self.set_limits(limits)
        self.s, self.rate, self.rate_dot = 0.0, rate, 0.0

    def set_limits(self, limits: ClockLimits) -> None:
        self._inp.max_velocity = [10.0]
        self._inp.max_acceleration = [limits.max_acceleration]
        self._inp.max_jerk = [limits.max_jerk]

    def tick(self, target_rate: float) -> None:
        """Advance one cycle toward ``target_rate`` (clipped to [0, 1])."""
        self._inp.target_velocity = [float(np.clip(target_rate, 0.0, 1.0))]
        result = self._otg.update(self._inp, self._out)
        if result not in (Result.Working, Result.Finished):
            raise RuntimeError(f"path clock: ruckig update failed ({result})")
        self.s = self._out.new_position[0]
        self.rate = max(self._out.new_velocity[0], 0.0)
        self.rate_dot = self._out.new_acceleration[0]
        self._out.pass_to_input(self._inp)

    @property
    def stopped(self) -> bool:
        return self.rate <= 1e-9 and abs(self.rate_dot) <= 1e-9


def sample_at(times_dt: float, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray, s: float):
    """q, q', q'' at trajectory time ``s``: cubic Hermite for q, linear for the derivatives."""
    last = q.shape[0] - 1
    x = min(max(s / times_dt, 0.0), float(last))
    i = min(int(x), max(last - 1, 0))
    if last == 0:
        return q[0].copy(), dq[0].copy(), ddq[0].copy()
    u = x - i
    h = times_dt
    h00 = 2 * u**3 - 3 * u**2 + 1
    h10 = u**3 - 2 * u**2 + u
    h01 = -2 * u**3 + 3 * u**2
    h11 = u**3 - u**2
    position = h00 * q[i] + h10 * h * dq[i] + h01 * q[i + 1] + h11 * h * dq[i + 1]
    velocity = (1 - u) * dq[i] + u * dq[i + 1]
    acceleration = (1 - u) * ddq[i] + u * ddq[i + 1]
    return position, velocity, acceleration
