"""Free moves and many synchronised axes: ruckig state to state, sampled in numpy."""

from __future__ import annotations

import numpy as np
import pytest
from ruckig import InputParameter, Ruckig
from ruckig import Trajectory as RuckigTrajectory

from drapecell.core.errors import PlanningError
from drapecell.core.motion.axes import stack_limits, uniform_limits
from drapecell.core.motion.joint_moves import rest_to_rest, state_to_state
from drapecell.core.motion.ruckig_sampling import sample_ruckig
from drapecell.core.motion.validate import validate_trajectory

from .test_path_timing import assert_within_limits_by_finite_differences


def grid_limits(rows: int = 12, cols: int = 10):
    names = tuple(f"cup_{r}_{c}" for r in range(rows) for c in range(cols))
    return uniform_limits(names, 0.0, 0.1, 0.05, 0.5, 5.0)  # stroke [m], m/s, m/s², m/s³


def test_sampling_matches_ruckig_at_time():
    rng = np.random.default_rng(5)
    dof = 7
    otg, inp, traj = Ruckig(dof), InputParameter(dof), RuckigTrajectory(dof)
    inp.current_position = rng.uniform(-1, 1, dof).tolist()
    inp.current_velocity = rng.uniform(-0.3, 0.3, dof).tolist()
    inp.current_acceleration = rng.uniform(-0.5, 0.5, dof).tolist()
    inp.target_position = rng.uniform(-1, 1, dof).tolist()
    inp.target_velocity = rng.uniform(-0.2, 0.2, dof).tolist()
    inp.target_acceleration = [0.0] * dof
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0] * dof, [2.0] * dof, [10.0] * dof
    otg.calculate(inp, traj)
    times = np.linspace(0.0, traj.duration + 0.2, 777)  # past the end too
    ours = sample_ruckig(traj, times)
    theirs = [np.array([traj.at_time(float(t))[k] for t in times]) for k in range(3)]
    for a, b in zip(ours, theirs):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_126_axes_move_together_within_their_limits(ur10):
    limits = stack_limits(ur10.limits, grid_limits())
    assert len(limits.names) == 126
    rng = np.random.default_rng(9)
    start = np.concatenate([np.array([0.0, -1.2, 1.8, -2.2, -1.57, 0.0]), rng.uniform(0.0, 0.1, 120)])
    goal = np.concatenate([start[:6] + rng.uniform(-0.5, 0.5, 6), rng.uniform(0.0, 0.1, 120)])
    traj = rest_to_rest(start, goal, limits, 0.002)
    np.testing.assert_allclose(traj.q[0], start, atol=1e-12)
    np.testing.assert_allclose(traj.q[-1], goal, atol=1e-9)
    report = validate_trajectory(traj, limits)
    assert report.ok, report.first_failure()
    assert_within_limits_by_finite_differences(traj, limits)
    # synchronised: every axis that moves is still moving until shortly before the end
    moving = np.abs(goal - start) > 1e-3
    last_motion = np.array([np.flatnonzero(np.abs(traj.dq[:, j]) > 1e-6).max() for j in np.flatnonzero(moving)])
    assert last_motion.min() >= traj.samples - 30


def test_state_to_state_from_motion(ur10):
    limits = ur10.limits
    q0 = np.array([0.0, -1.2, 1.8, -2.2, -1.57, 0.0])
    dq0 = np.array([0.3, 0.0, -0.2, 0.0, 0.1, 0.0])
    traj = state_to_state(q0, q0 + 0.2, limits, 0.002, dq_start=dq0)
    np.testing.assert_allclose(traj.dq[0], dq0, atol=1e-12)
    assert validate_trajectory(traj, limits).ok


def test_limits_must_have_unique_names(ur10):
    with pytest.raises(ValueError, match="repeated: .*shoulder_pan_joint"):
        stack_limits(ur10.limits, ur10.limits)


def test_goal_outside_the_limits_is_refused():
    limits = grid_limits(1, 2)
    with pytest.raises(PlanningError, match="cup_0_1 = 0.2000 rad is outside"):
        rest_to_rest(np.array([0.0, 0.0]), np.array([0.05, 0.2]), limits, 0.002)
