"""Timing the drape: synchronized grid and arm motions and each cup's suction release.

Phases (each a separate command, so no phase needs two drivers to share a clock sample by
sample except the first, which is one ruckig problem over the arm's joints and all actuators):
  1. approach + preshape: the arm goes to the approach pose while every actuator goes to its
     preshape stroke — one state-to-state profile over 6 + N axes, so both arrive together;
  2. descend: the arm lowers the tool to the hover pose (clearance over the drape location);
  3. wave: each active cup extends by the clearance on the same jerk-limited ruckig profile,
     shifted so it lands at its touchdown time; its valve opens (suction off) as it lands;
  4. lift-off: every cup retracts (synchronized);
  5. retract: the arm goes back to the approach pose.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import PlanningError
from ..limits import JointLimits
from ..motion.axes import stack_limits
from ..motion.joint_moves import rest_to_rest, state_to_state
from ..motion.trajectory import Trajectory
from .grid_model import GridModel, stroke_problem


@dataclass
class GridMotion:
    """One grid trajectory as planned: strokes K × N at ``dt`` and (sample, cups, on) suction events."""

    name: str
    dt: float
    stroke: np.ndarray
    suction: list[tuple[int, list[int], bool]] = field(default_factory=list)

    @property
    def duration(self) -> float:
        return (self.stroke.shape[0] - 1) * self.dt


def synchronized(
    q0: np.ndarray,
    q1: np.ndarray,
    arm_limits: JointLimits,
    s0: np.ndarray,
    s1: np.ndarray,
    grid_limits: JointLimits,
    arm_dt: float,
    grid_dt: float,
) -> tuple[Trajectory, np.ndarray]:
    """The arm from q0 to q1 and the actuators from s0 to s1 as one time-synchronized ruckig move;
    returns the arm's part at ``arm_dt`` and the strokes at ``grid_dt`` (same duration)."""
    limits = stack_limits(arm_limits, grid_limits)
    arm = len(arm_limits.names)
    both = state_to_state(np.r_[q0, s0], np.r_[q1, s1], limits, arm_dt)
    traj = Trajectory(tuple(arm_limits.names), arm_dt, both.q[:, :arm], both.dq[:, :arm], both.ddq[:, :arm], arm_limits)
    grid = state_to_state(np.r_[q0, s0], np.r_[q1, s1], limits, grid_dt).q[:, arm:]
    return traj, grid


def clearance_profile(distance_m: float, limits: JointLimits, dt: float) -> np.ndarray:
    """Samples (K,) of one actuator's jerk-limited rest-to-rest move over ``distance_m`` (from 0)."""
    one = JointLimits(("a",), np.array([-1.0]), np.array([1.0]), limits.max_velocity[:1], limits.max_acceleration[:1], limits.max_jerk[:1])
    return rest_to_rest(np.zeros(1), np.array([distance_m]), one, dt).q[:, 0]


def wave_motion(
    pre: np.ndarray, touch: np.ndarray, active: np.ndarray, touchdown_s: np.ndarray, limits: JointLimits, dt: float, settle_s: float = 0.2
) -> tuple[GridMotion, np.ndarray]:
    """Every active cup from its preshape to its touchdown stroke, landing at ``touchdown_s``
    (A,) after the first lands; suction off at each landing. Returns the motion and the landing
    sample of each active cup."""
    distance = touch[active] - pre[active]
    if np.ptp(distance) > 1e-9:
        raise PlanningError("wave: every active cup must travel the same clearance from preshape to touchdown")
    profile = clearance_profile(float(distance[0]), limits, dt)
    rise = len(profile) - 1
    land = np.round(np.asarray(touchdown_s) / dt).astype(int) + rise  # sample at which each cup is down
    total = int(land.max()) + int(np.ceil(settle_s / dt)) + 1
    stroke = np.tile(pre, (total, 1))
    k = np.arange(total)[:, None]
    offset = np.clip(k - (land - rise)[None, :], 0, rise)
    stroke[:, active] = pre[active][None, :] + profile[offset]
    cups = np.flatnonzero(active)
    events: dict[int, list[int]] = {}
    for cup, at in zip(cups, land):
        events.setdefault(int(at), []).append(int(cup))
    return GridMotion("wave", dt, stroke, [(at, c, False) for at, c in sorted(events.items())]), land


def check_grid(motion: GridMotion, model: GridModel, limits: JointLimits) -> None:
    """PlanningError naming the phase, sample and cup when a planned grid motion breaks a limit."""
    problem = stroke_problem(motion.stroke, motion.dt, model, limits.max_velocity, limits.max_acceleration, limits.max_jerk)
    if problem:
        raise PlanningError(f"grid {motion.name}: {problem}")
