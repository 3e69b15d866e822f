"""Free-space moves: ruckig state-to-state in joint space, rest to rest.

Waypoints are joined as separate rest-to-rest segments: each stays jerk-limited and exactly
time-synchronised across joints, and no segment needs ruckig's ``intermediate_positions``
(which calls a cloud service the cell must never depend on).
"""

from __future__ import annotations

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError
from ruckig import Trajectory as RuckigTrajectory

from ..errors import PlanningError
from ..limits import JointLimits
from .ruckig_sampling import sample_ruckig
from .trajectory import Trajectory


def _check_inside(label: str, q: np.ndarray, limits: JointLimits) -> None:
    dof = len(limits.names)
    if q.shape != (dof,) or not np.all(np.isfinite(q)):
        raise PlanningError(f"joint move {label} must be {dof} finite joint positions, got {q.tolist()}")
    outside = np.flatnonzero((q < limits.lower) | (q > limits.upper))
    if outside.size:
        j = outside[0]
        raise PlanningError(
            f"joint move {label}: {limits.names[j]} = {q[j]:.4f} rad is outside [{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]"
        )


def rest_to_rest(q_start: np.ndarray, q_goal: np.ndarray, limits: JointLimits, dt: float) -> Trajectory:
    """A time-synchronised, jerk-limited move from rest at ``q_start`` to rest at ``q_goal``."""
    return state_to_state(q_start, q_goal, limits, dt)


def state_to_state(
    q_start: np.ndarray,
    q_goal: np.ndarray,
    limits: JointLimits,
    dt: float,
    *,
    dq_start: np.ndarray | None = None,
    ddq_start: np.ndarray | None = None,
    dq_goal: np.ndarray | None = None,
    ddq_goal: np.ndarray | None = None,
) -> Trajectory:
    """A time-synchronised, jerk-limited move between two states of any number of axes.

    All axes (an arm's joints and a grid tool's actuators alike, see :func:`stack_limits`) arrive
    together; velocities and accelerations default to rest. When the goal is not at rest, the last
    sample keeps the profile's end state (it lies at the exact end time, possibly less than ``dt``
    after the one before).
    """
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    _check_inside("start", q_start, limits)
    _check_inside("goal", q_goal, limits)
    dof = len(limits.names)
    zeros = np.zeros(dof)

    def state(value):
        return (zeros if value is None else np.asarray(value, dtype=float)).tolist()

    otg = Ruckig(dof)
    inp = InputParameter(dof)
    inp.current_position = q_start.tolist()
    inp.current_velocity = state(dq_start)
    inp.current_acceleration = state(ddq_start)
    inp.target_position = q_goal.tolist()
    inp.target_velocity = state(dq_goal)
    inp.target_acceleration = state(ddq_goal)
    inp.max_velocity = limits.max_velocity.tolist()
    inp.max_acceleration = limits.max_acceleration.tolist()
    inp.max_jerk = limits.max_jerk.tolist()
    profile = RuckigTrajectory(dof)
    try:
        result = otg.calculate(inp, profile)
    except RuckigError as error:
        raise PlanningError(f"ruckig rejected the joint move: {str(error).strip().splitlines()[0]}") from error
    if result not in (Result.Working, Result.Finished):
        raise PlanningError(f"ruckig could not time the joint move ({result})")
    at_rest = dq_goal is None and ddq_goal is None
    return sample_profile(profile, dof, dt, limits, at_rest=at_rest)


def sample_profile(profile: RuckigTrajectory, dof: int, dt: float, limits: JointLimits, *, at_rest: bool = True) -> Trajectory:
    """Sample a ruckig profile every ``dt``; the last sample is the profile's end state."""
    duration = profile.duration
    count = max(int(np.ceil(duration / dt - 1e-9)), 0) + 1
    times = np.minimum(np.arange(count) * dt, duration)
    q, dq, ddq = sample_ruckig(profile, times)
    if at_rest:
        dq[-1] = 0.0
        ddq[-1] = 0.0
    return Trajectory(tuple(limits.names), dt, q, dq, ddq, limits)


def through_waypoints(waypoints: list[np.ndarray], limits: JointLimits, dt: float) -> Trajectory:
    """Rest-to-rest segments through each joint-space waypoint in order (the first is the start)."""
    if len(waypoints) < 2:
        raise PlanningError("a joint move needs a start and at least one goal")
    trajectory = rest_to_rest(waypoints[0], waypoints[1], limits, dt)
    for a, b in zip(waypoints[1:-1], waypoints[2:]):
        trajectory = trajectory.then(rest_to_rest(a, b, limits, dt))
    return trajectory
