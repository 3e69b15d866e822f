"""Skill lifecycle, control, robot kinematics and the move skill's planning."""

from __future__ import annotations

import threading
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.errors import PlanningError
from drapecell.core.limits import FREE_MOVE_TCP_SPEED_M_S
from drapecell.core.motion.validate import validate_trajectory
from drapecell.core.recipe import PoseSpec
from drapecell.core.robot import load_robot, pose_from_wire, pose_to_wire
from drapecell.core.skill import Control, PlanContext, Status, StepStatus
from drapecell.skills.move import MoveParams, MoveSkill

ROBOT = load_robot("ur10")
HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])


def test_status_lifecycle_allows_only_the_documented_transitions():
    status = StepStatus()
    for step in (Status.PLANNING, Status.READY, Status.RUNNING, Status.PAUSED, Status.RUNNING, Status.SUCCEEDED):
        status.to(step)
    with pytest.raises(ValueError, match="succeeded → running"):
        status.to(Status.RUNNING)
    fresh = StepStatus()
    with pytest.raises(ValueError):
        fresh.to(Status.SUCCEEDED)


def test_control_wakes_a_waiter_and_keeps_the_first_abort_reason():
    control = Control()
    woke = threading.Event()

    def waiter():
        control.wait_for_change(10.0)
        woke.set()

    thread = threading.Thread(target=waiter)
    thread.start()
    control.abort("first")
    control.abort("second")
    thread.join(5.0)
    assert woke.is_set() and control.abort_reason == "first"


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6), st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3))
def test_tcp_jacobian_matches_finite_differences(q, offset):
    robot = load_robot("ur10")
    T = np.eye(4)
    T[:3, 3] = offset
    model = type(robot)(robot.name, robot.urdf, T)
    q = np.asarray(q)
    J = model.tcp_jacobian(q)
    eps = 1e-6
    for j in range(6):
        step = np.zeros(6)
        step[j] = eps
        dp = (model.fk(q + step)[:3, 3] - model.fk(q - step)[:3, 3]) / (2 * eps)
        assert np.allclose(dp, J[:3, j], atol=1e-6)


def test_pose_wire_round_trip():
    T = ROBOT.fk(HOME + 0.3)
    assert np.allclose(pose_from_wire(pose_to_wire(T)), T, atol=1e-12)


def ctx(poses: dict, cap: float = FREE_MOVE_TCP_SPEED_M_S) -> PlanContext:
    recipe = SimpleNamespace(model=SimpleNamespace(safety=SimpleNamespace(free_move_tcp_speed_m_s=cap)))
    return PlanContext(recipe=recipe, robot=ROBOT, q_start=HOME, named_poses=poses, dt=0.002, step_index=0, cobot="arm")


def test_move_plans_through_joint_and_cartesian_poses_within_every_limit():
    poses = {
        "left": PoseSpec(position=[-0.75, -0.3, 0.35], rpy_deg=[180, 0, 0]),
        "right": PoseSpec(position=[-0.75, 0.3, 0.35], rpy_deg=[180, 0, 90]),
        "home": PoseSpec(joints_deg=[0, -90, 90, -90, -90, 0]),
    }
    plan = MoveSkill().plan(ctx(poses, cap=0.3), MoveParams(through=["left", "right", "home"], speed_fraction=1.0))
    traj = plan.trajectories[0]
    report = validate_trajectory(traj, ROBOT.limits, robot=ROBOT, tcp_speed_limit=0.3)
    assert report.ok, report.first_failure()
    # the TCP really visits the Cartesian poses (rest points of the rest-to-rest legs)
    rests = [i for i in range(1, traj.samples - 1) if np.allclose(traj.dq[i], 0) and not np.allclose(traj.dq[i - 1], 0)]
    positions = [ROBOT.fk(traj.q[i])[:3, 3] for i in rests]
    assert any(np.allclose(p, [-0.75, -0.3, 0.35], atol=1e-4) for p in positions)
    assert any(np.allclose(p, [-0.75, 0.3, 0.35], atol=1e-4) for p in positions)
    assert np.allclose(traj.q[-1], HOME)
    # the TCP cap bound, so the move was slowed below the requested fraction
    assert plan.metrics["speed_fraction"] < 1.0


def test_move_to_an_unreachable_pose_names_it():
    poses = {"far": PoseSpec(position=[-3.0, 0.0, 0.3], rpy_deg=[180, 0, 0])}
    with pytest.raises(PlanningError, match="pose 'far': IK did not reach the pose"):
        MoveSkill().plan(ctx(poses), MoveParams(through=["far"]))
