"""Free-space moves: ruckig state-to-state in joint space, rest to rest.

Waypoints are joined as separate rest-to-rest segments: each stays jerk-limited and exactly
time-synchronised across joints, and no segment needs ruckig's ``intermediate_positions``
(which calls a cloud service the cell must never depend on).
"""

from __future__ import annotations

import numpy as np
from ruckig import InputParameter, Result, Ruckig
from ruckig import Trajectory as RuckigTrajectory

from ..errors import PlanningError
from ..limits import JointLimits
from .trajectory import Trajectory


def rest_to_rest(q_start: np.ndarray, q_goal: np.ndarray, limits: JointLimits, dt: float) -> Trajectory:
    """A time-synchronised, jerk-limited move from rest at ``q_start`` to rest at ``q_goal``."""
    q_start = np.asarray(q_start, dtype=float)
    q_goal = np.asarray(q_goal, dtype=float)
    dof = len(limits.names)
    for label, q in (("start", q_start), ("goal", q_goal)):
        if q.shape != (dof,) or not np.all(np.isfinite(q)):
            raise PlanningError(f"joint move {label} must be {dof} finite joint positions, got {q.tolist()}")
        outside = np.flatnonzero((q < limits.lower) | (q > limits.upper))
        if outside.size:
            j = outside[0]
            raise PlanningError(
                f"joint move {label}: {limits.names[j]} = {q[j]:.4f} rad is outside "
                f"[{limits.lower[j]:.4f}, {limits.upper[j]:.4f}]"
            )
    otg = Ruckig(dof)
    inp = InputParameter(dof)
    inp.current_position = q_start.tolist()
    inp.current_velocity = [0.0] * dof
    inp.current_acceleration = [0.0] * dof
    inp.target_position = q_goal.tolist()
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity = limits.max_velocity.tolist()
    inp.max_acceleration = limits.max_acceleration.tolist()
    inp.max_jerk = limits.max_jerk.tolist()
    profile = RuckigTrajectory(dof)
    result = otg.calculate(inp, profile)
    if result not in (Result.Working, Result.Finished):
        raise PlanningError(f"ruckig could not time the joint move ({result})")
    return sample_profile(profile, dof, dt, limits)


def sample_profile(profile: RuckigTrajectory, dof: int, dt: float, limits: JointLimits) -> Trajectory:
    """Sample a ruckig profile every ``dt``; the last sample is the profile's end state."""
    duration = profile.duration
    count = max(int(np.ceil(duration / dt - 1e-9)), 0) + 1
    q = np.empty((count, dof))
    dq = np.empty((count, dof))
    ddq = np.empty((count, dof))
    for i in range(count):
        position, velocity, acceleration = profile.at_time(min(i * dt, duration))
        q[i], dq[i], ddq[i] = position, velocity, acceleration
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
