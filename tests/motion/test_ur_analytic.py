"""Closed-form UR inverse kinematics against the URDF's forward kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drapecell.core.motion.ur_analytic import nearest_first, ur_geometry, ur_ik
from drapecell.core.robot import load_robot

joints = st.lists(st.floats(-math.pi, math.pi, allow_nan=False), min_size=6, max_size=6)


@pytest.mark.parametrize("name", ["ur3", "ur5", "ur10"])
def test_the_chain_parameters_come_from_the_urdf(name):
    g = ur_geometry(load_robot(name))
    expected = {"ur3": (0.1519, -0.24365, -0.21325), "ur5": (0.089159, -0.425, -0.39225), "ur10": (0.1273, -0.612, -0.5723)}[name]
    assert (g.d1, g.a2, g.a3) == pytest.approx(expected)


@settings(max_examples=60, deadline=None)
@given(q=joints, name=st.sampled_from(["ur5", "ur10"]))
def test_every_solution_reaches_the_pose_and_the_one_it_came_from_is_among_them(q, name):
    robot = load_robot(name)
    q = np.array(q)
    # at the elbow (q3 = 0) and wrist (q5 = 0) singularities the solutions are seeds only: the
    # square root of round-off near acos(1), and q4 and q6 trade off
    regular = abs(math.sin(q[2])) > 1e-3 and abs(math.sin(q[4])) > 1e-3
    T = robot.fk(q)
    solutions = ur_ik(ur_geometry(robot), T)
    assert solutions and len(solutions) <= 8
    for s in solutions:
        assert np.abs(robot.fk(s) - T).max() < (1e-8 if regular else 1e-3)
    if regular:
        closest = min(np.abs(np.angle(np.exp(1j * (s - q)))).max() for s in solutions)
        assert closest < 1e-6


@pytest.mark.parametrize("name", ["ur3", "ur5", "ur10"])
@pytest.mark.parametrize("q", [[0.0, 0.0, 0.0, -1.0, 0.0, 0.0], [0.3, -1.0, 0.0, 2.0, math.pi, 1.0], [0.0] * 6])
def test_a_stretched_elbow_with_the_wrist_in_line_still_has_solutions(name, q):
    # joints 4 and 6 in line leave q6 free for the orientation, but q6 also turns the wrist point,
    # and with the elbow stretched only one q6 keeps it within reach (found by the property test)
    robot = load_robot(name)
    T = robot.fk(np.array(q))
    solutions = ur_ik(ur_geometry(robot), T)
    assert solutions
    assert max(float(np.abs(robot.fk(s) - T).max()) for s in solutions) < 1e-6


def test_nearest_first_keeps_solutions_within_the_limits_and_orders_by_distance():
    robot = load_robot("ur10")
    q_ref = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    T = robot.fk(q_ref + np.array([0.2, 0.1, -0.1, 0.3, 0.2, 2.5]))
    ordered = nearest_first(ur_ik(ur_geometry(robot), T), q_ref, robot.limits.lower, robot.limits.upper)
    distances = [float(np.abs(q - q_ref).sum()) for q in ordered]
    assert distances == sorted(distances) and len(ordered) >= 4
    assert all(np.all(q >= robot.limits.lower) and np.all(q <= robot.limits.upper) for q in ordered)
    assert np.abs(ordered[0] - (q_ref + np.array([0.2, 0.1, -0.1, 0.3, 0.2, 2.5]))).max() < 1e-6


def test_a_pose_out_of_reach_has_no_solution():
    robot = load_robot("ur10")
    T = np.eye(4)
    T[:3, 3] = [2.5, 0.0, 0.0]
    assert ur_ik(ur_geometry(robot), T) == []
