"""Path timing: the sampled trajectory stays on the path and inside every limit, judged by finite
differences of the positions alone (independent of the dq, ddq the planner reports)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drapecell.core.errors import PlanningError
from drapecell.core.limits import APPROACH_TCP_SPEED_M_S, COLLABORATIVE_TCP_SPEED_M_S, PATH_DEVIATION_TOLERANCE_M
from drapecell.core.motion.deviation import path_deviation
from drapecell.core.motion.kinematics import BatchKinematics
from drapecell.core.motion.path_ik import solve_path_ik
from drapecell.core.motion.path_timing import time_joint_path
from drapecell.core.motion.plan import PathPlan, plan_tool_path
from drapecell.core.motion.surface_path import CONTACT, ToolPath, line_path, surface_path
from drapecell.core.motion.validate import structure_problem

from .conftest import seed_facing

SLACK = 1e-6  # relative round-off allowance on limits a planner aims at exactly


def assert_within_limits_by_finite_differences(traj, limits) -> None:
    q, dt = traj.q, traj.dt
    velocity = np.diff(q, axis=0) / dt  # the mean of dq over each step: bounded by max |dq|
    acceleration = np.diff(q, 2, axis=0) / dt**2  # a weighted mean of ddq over two steps
    jerk = np.diff(q, 3, axis=0) / dt**3  # a weighted mean of the jerk over three steps
    for name, values, bound in (
        ("velocity", velocity, limits.max_velocity),
        ("acceleration", acceleration, limits.max_acceleration),
        ("jerk", jerk, limits.max_jerk),
    ):
        ratio = np.abs(values) / bound
        i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        assert ratio[i, j] <= 1.0 + SLACK + 1e-9 / bound[j], f"{name} {values[i, j]:.4f} > {bound[j]} at {i}, joint {j}"


def assert_consistent_derivatives(traj) -> None:
    """dq, ddq agree with central differences of q (to the size of the jerk's effect over dt)."""
    q, dq, ddq, dt = traj.q, traj.dq, traj.ddq, traj.dt
    central_v = (q[2:] - q[:-2]) / (2 * dt)
    central_a = (q[2:] - 2 * q[1:-1] + q[:-2]) / dt**2
    jmax = traj.limits.max_jerk
    assert np.all(np.abs(central_v - dq[1:-1]) <= jmax * dt**2 / 6 + 1e-9)
    assert np.all(np.abs(central_a - ddq[1:-1]) <= jmax * dt / 3 + 1e-6)


def assert_follows_path(robot, plan: PathPlan, tolerance: float = PATH_DEVIATION_TOLERANCE_M) -> None:
    traj = plan.trajectory
    every = np.arange(0, traj.samples, 7)
    positions = np.array([robot.fk(traj.q[i])[:3, 3] for i in every])  # pinocchio, one by one
    distance = path_deviation(positions, plan.tool_path.positions).distance
    assert distance.max() <= tolerance
    speed = np.linalg.norm(np.diff(BatchKinematics(robot).tcp_positions(traj.q), axis=0), axis=1) / traj.dt
    cap = np.maximum(plan.tcp_speed_limit[:-1], plan.tcp_speed_limit[1:])
    assert np.all(speed <= cap * (1 + 1e-3))


def check_plan(robot, plan: PathPlan) -> None:
    traj = plan.trajectory
    assert structure_problem(traj) == ""
    assert plan.report.ok, plan.report.first_failure()
    assert_within_limits_by_finite_differences(traj, traj.limits)
    assert_consistent_derivatives(traj)
    assert_follows_path(robot, plan)
    assert np.all(np.diff(plan.timed.s) >= -1e-12) and np.all(plan.timed.s_dot >= -1e-12)
    np.testing.assert_allclose(traj.q[0], plan.joint_path.q[0], atol=1e-12)
    np.testing.assert_allclose(traj.q[-1], plan.joint_path.q[-1], atol=1e-9)
    np.testing.assert_array_equal(traj.dq[[0, -1]], 0.0)
    assert traj.duration >= plan.timed.lower_bound
    # the tool comes to rest at every corner of the path (landing, lifting off)
    for stop in plan.tool_path.stops[1:-1]:
        k = int(np.argmin(np.abs(plan.timed.s - plan.tool_path.s[stop])))
        assert plan.timed.s_dot[k] < 1e-3


def test_line_stroke_is_fast_within_limits_and_on_the_path(ur10, ur10_ik):
    path = line_path([0.8, -0.2, 0.0], [0.5, 0.25, 0.0], [0.0, 0.0, 1.0], depth=0.002, tilt_rad=0.3)
    plan = plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    check_plan(ur10, plan)
    contact = plan.tool_path.kind == CONTACT
    # the speed caps are reached: contact at the collaborative cap, approach at its own
    peak_contact = plan.timed.s_dot[np.isin(np.searchsorted(path.s, plan.timed.s), np.flatnonzero(contact))].max()
    assert peak_contact == pytest.approx(COLLABORATIVE_TCP_SPEED_M_S, rel=0.01)
    assert plan.timed.s_dot[plan.timed.s < path.s[path.stops[1]]].max() == pytest.approx(APPROACH_TCP_SPEED_M_S, rel=0.01)
    # time-optimal up to the jerk-limited ramps at its four rests
    assert plan.trajectory.duration < plan.timed.lower_bound + 2.5


def test_slower_joint_limits_make_a_joint_limited_profile(ur10, ur10_ik):
    path = line_path([0.8, -0.2, 0.0], [0.5, 0.25, 0.0], [0.0, 0.0, 1.0])
    seed = seed_facing(path.positions[0])
    fast = plan_tool_path(ur10, path, seed, ik=ur10_ik)
    slow_limits = ur10.limits.scaled(0.1)
    slow = plan_tool_path(ur10, path, seed, ik=ur10_ik, limits=slow_limits)
    check_plan(ur10, slow)
    assert slow.trajectory.duration > 2 * fast.trajectory.duration
    # some joint limit is what bounds it now, and it is nearly reached
    ratio = max(
        np.max(np.abs(slow.trajectory.dq) / slow_limits.max_velocity),
        np.max(np.abs(slow.trajectory.ddq) / slow_limits.max_acceleration),
        np.max(np.abs(slow.trajectory.jerk()) / slow_limits.max_jerk),
    )
    assert 0.5 < ratio <= 1.0 + SLACK


def test_dt_is_honoured(ur10, ur10_ik):
    path = line_path([0.7, -0.05, 0.0], [0.7, 0.05, 0.0], [0.0, 0.0, 1.0])
    plan = plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik, dt=0.004)
    assert plan.trajectory.dt == 0.004
    check_plan(ur10, plan)


def test_bad_speed_limit_is_refused(ur10, ur10_ik):
    path = line_path([0.7, -0.05, 0.0], [0.7, 0.05, 0.0], [0.0, 0.0, 1.0])
    joints = solve_path_ik(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    with pytest.raises(PlanningError, match="TCP speed limit"):
        time_joint_path(joints, ur10.limits, tcp_speed_limit=0.0)


def test_repeated_point_is_refused(ur10, ur10_ik):
    path = line_path([0.7, -0.05, 0.0], [0.7, 0.05, 0.0], [0.0, 0.0, 1.0], clearance=0.0)
    joints = solve_path_ik(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    joints.s[10] = joints.s[9]
    with pytest.raises(PlanningError, match="does not increase") as info:
        time_joint_path(joints, ur10.limits, tcp_speed_limit=0.25)
    assert info.value.index == 10


# --- properties over the UR10's table workspace: lines and arcs 0.4–1.0 m in front of the base --


def _polar(r, phi, z):
    return np.array([r * np.cos(phi), r * np.sin(phi), z])


@st.composite
def table_lines(draw):
    r1, r2 = draw(st.floats(0.45, 0.95)), draw(st.floats(0.45, 0.95))
    phi1 = draw(st.floats(-0.6, 0.6))
    phi2 = phi1 + draw(st.floats(-0.5, 0.5))
    z = draw(st.floats(-0.02, 0.05))
    start, end = _polar(r1, phi1, z), _polar(r2, phi2, z)
    length = np.linalg.norm(end - start)
    if length < 0.03:
        end = start + 0.03 * np.array([np.cos(phi1 + 1.0), np.sin(phi1 + 1.0), 0.0])
    return np.stack([start, end]), np.tile([0.0, 0.0, 1.0], (2, 1))


@st.composite
def table_arcs(draw):
    center = _polar(draw(st.floats(0.55, 0.85)), draw(st.floats(-0.5, 0.5)), draw(st.floats(-0.02, 0.05)))
    radius = draw(st.floats(0.05, 0.15))
    start = draw(st.floats(0.0, 2 * np.pi))
    sweep = draw(st.floats(0.5, 3.0)) * draw(st.sampled_from([-1.0, 1.0]))
    count = draw(st.integers(5, 60))
    angle = start + sweep * np.linspace(0.0, 1.0, count)
    points = center + radius * np.stack([np.cos(angle), np.sin(angle), np.zeros(count)], axis=1)
    return points, np.tile([0.0, 0.0, 1.0], (count, 1))


tool_pose = st.tuples(st.floats(-0.3, 0.3), st.floats(0.0, 0.003))  # tilt [rad], depth [m]
property_settings = settings(
    max_examples=40, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)


@property_settings
@given(curve=table_lines(), tool=tool_pose)
def test_random_lines_on_the_table(ur10, ur10_ik, curve, tool):
    points, normals = curve
    path = surface_path(points, normals, tilt_rad=tool[0], depth=tool[1])
    plan = plan_tool_path(ur10, path, seed_facing(points[0]), ik=ur10_ik)
    check_plan(ur10, plan)


@property_settings
@given(curve=table_arcs(), tool=tool_pose)
def test_random_arcs_on_the_table(ur10, ur10_ik, curve, tool):
    points, normals = curve
    path = surface_path(points, normals, tilt_rad=tool[0], depth=tool[1])
    plan = plan_tool_path(ur10, path, seed_facing(points[0]), ik=ur10_ik)
    check_plan(ur10, plan)


def test_a_tool_path_in_a_moved_cell(ur10, ur10_ik):
    """World ≠ base: the mould and the robot both placed in the cell; the plan is in base."""
    from scipy.spatial.transform import Rotation

    T_world_base = np.eye(4)
    T_world_base[:3, :3] = Rotation.from_euler("z", 0.7).as_matrix()
    T_world_base[:3, 3] = [1.0, 2.0, 0.8]
    T_world_mould = T_world_base.copy()
    T_world_mould[:3, 3] += T_world_base[:3, :3] @ [0.7, 0.0, -0.02]
    points = np.array([[-0.1, -0.1, 0.0], [0.1, 0.1, 0.0]])
    world_path = surface_path(points, np.tile([0.0, 0.0, 1.0], (2, 1)), T_world_mould=T_world_mould)
    plan = plan_tool_path(ur10, world_path, seed_facing(np.array([0.7, 0.0, 0.0])), T_world_base=T_world_base, ik=ur10_ik)
    check_plan(ur10, plan)
    expected: ToolPath = world_path.transformed(np.linalg.inv(T_world_base))
    np.testing.assert_allclose(ur10.fk(plan.trajectory.q[-1]), expected.T[-1], atol=1e-8)


def test_ur5_stroke(ur5):
    path = line_path([0.45, -0.15, 0.02], [0.5, 0.15, 0.02], [0.0, 0.0, 1.0], tilt_rad=-0.2)
    plan = plan_tool_path(ur5, path, seed_facing(path.positions[0]))
    check_plan(ur5, plan)


def test_a_plan_that_fails_validation_says_which_check(ur10, ur10_ik):
    path = line_path([0.7, -0.05, 0.0], [0.7, 0.05, 0.0], [0.0, 0.0, 1.0])
    with pytest.raises(PlanningError, match="fails validation: path deviation"):
        plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik, path_tolerance=1e-12)
