"""IK along a path: exact poses, one branch, limits, singularity margin, and located failures."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.errors import PlanningError
from drapecell.core.motion.kinematics import BatchKinematics
from drapecell.core.motion.path_ik import PathIkSettings, solve_path_ik
from drapecell.core.motion.surface_path import line_path, surface_path

from .conftest import seed_facing


def _arc(center, radius, start, sweep, count=40):
    angle = start + sweep * np.linspace(0.0, 1.0, count)
    points = np.stack([center[0] + radius * np.cos(angle), center[1] + radius * np.sin(angle), np.zeros(count)], axis=1)
    return points, np.tile([0.0, 0.0, 1.0], (count, 1))


def test_arc_is_solved_exactly_and_continuously(ur10, ur10_ik):
    points, normals = _arc([0.7, 0.0], 0.2, -np.pi / 2, np.pi)
    path = surface_path(points, normals, tilt_rad=0.2)
    joints = solve_path_ik(ur10, path, seed_facing(points[0]), ik=ur10_ik)
    poses = BatchKinematics(ur10).tcp_poses(joints.q)
    np.testing.assert_allclose(poses, path.T, atol=1e-9)
    # one branch: joint steps stay of the order of the point spacing (2 mm on a ~1 m arm)
    assert np.abs(np.diff(joints.q, axis=0)).max() < 0.02
    assert joints.sigma_min.min() > 0.02
    np.testing.assert_array_equal(joints.stops, path.stops)


def test_ur5_is_supported(ur5):
    path = line_path([0.45, -0.15, 0.05], [0.45, 0.15, 0.05], [0.0, 0.0, 1.0])
    joints = solve_path_ik(ur5, path, seed_facing(np.array([0.45, 0.0, 0.0])))
    np.testing.assert_allclose(BatchKinematics(ur5).tcp_poses(joints.q), path.T, atol=1e-9)


def test_unreachable_start_is_named(ur10, ur10_ik):
    path = line_path([1.6, 0.0, 0.0], [1.7, 0.0, 0.0], [0.0, 0.0, 1.0], clearance=0.0)
    with pytest.raises(PlanningError, match="out of reach") as info:
        solve_path_ik(ur10, path, seed_facing(np.array([1.0, 0.0, 0.0])), ik=ur10_ik)
    assert info.value.index == 0
    np.testing.assert_allclose(info.value.position, path.positions[0])


def test_stretching_out_stops_at_the_elbow_singularity(ur10, ur10_ik):
    # a stroke running outwards from 1.0 m to 1.8 m: the UR10 reaches about 1.3 m, and its elbow
    # straightens (a singularity) before the path leaves the workspace
    path = line_path([1.0, 0.0, 0.0], [1.8, 0.0, 0.0], [0.0, 0.0, 1.0], clearance=0.0)
    with pytest.raises(PlanningError, match="singularity") as info:
        solve_path_ik(ur10, path, seed_facing(np.array([1.0, 0.0, 0.0])), ik=ur10_ik)
    i = info.value.index
    assert i is not None and 0 < i < path.points
    assert 1.1 < np.linalg.norm(path.positions[i, :2]) < 1.45
    np.testing.assert_allclose(info.value.position, path.positions[i])
    # everything before that point is solvable, and the margin is what stopped it
    before = line_path(path.positions[0], path.positions[i], [0.0, 0.0, 1.0], clearance=0.0)
    joints = solve_path_ik(ur10, before, seed_facing(path.positions[0]), ik=ur10_ik, settings=PathIkSettings(singularity_margin=0.0))
    margin = PathIkSettings().singularity_margin
    assert joints.sigma_min[-1] < margin <= joints.sigma_min[:-1].min()


def test_wrist_flip_is_caught_as_a_joint_jump(ur10, ur10_ik):
    # the tool axis turns from down to along the shoulder axis over 10 cm: wrist 1 and 3 swing round
    u = np.linspace(0.0, 1.0, 30)
    points = np.stack([0.6 + 0.1 * u, 0.0 * u, 0.3 + 0.0 * u], axis=1)
    normals = np.stack([0.0 * u, np.sin(u * np.pi / 2), np.cos(u * np.pi / 2)], axis=1)
    path = surface_path(points, normals, clearance=0.0)
    loose = PathIkSettings(max_joint_step=np.inf)
    q = solve_path_ik(ur10, path, seed_facing(points[0]), ik=ur10_ik, settings=loose).q
    steps = np.abs(np.diff(q, axis=0)).max(axis=1)
    with pytest.raises(PlanningError, match="would jump") as info:
        solve_path_ik(ur10, path, seed_facing(points[0]), ik=ur10_ik)
    assert info.value.index == int(np.flatnonzero(steps > PathIkSettings().max_joint_step)[0]) + 1


def test_singularity_margin_is_a_setting(ur10, ur10_ik):
    path = line_path([0.7, -0.1, 0.0], [0.7, 0.1, 0.0], [0.0, 0.0, 1.0], clearance=0.0)
    joints = solve_path_ik(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    strict = PathIkSettings(singularity_margin=float(joints.sigma_min.max()) + 1e-3)
    with pytest.raises(PlanningError, match="singularity") as info:
        solve_path_ik(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik, settings=strict)
    assert info.value.index == int(np.flatnonzero(joints.sigma_min < strict.singularity_margin)[0])


def test_joint_limit_is_reported(ur10, ur10_ik):
    # the same arc with wrist 3 allowed only 0.1 rad around where the stroke starts
    import dataclasses

    from drapecell.core.robot import RobotModel

    points, normals = _arc([0.7, 0.0], 0.15, -np.pi / 2, np.pi)
    path = surface_path(points, normals, clearance=0.0)
    free = solve_path_ik(ur10, path, seed_facing(points[0]), ik=ur10_ik).q
    narrow = RobotModel(ur10.name, ur10.urdf, T_flange_tcp=ur10.T_flange_tcp)
    lower, upper = narrow.limits.lower.copy(), narrow.limits.upper.copy()
    lower[5], upper[5] = free[0, 5] - 0.1, free[0, 5] + 0.1
    narrow.limits = dataclasses.replace(narrow.limits, lower=lower, upper=upper)
    with pytest.raises(PlanningError, match="wrist_3_joint .* beyond its limits") as info:
        solve_path_ik(narrow, path, free[0])
    assert info.value.index == int(np.flatnonzero(np.abs(free[:, 5] - free[0, 5]) > 0.1)[0])
