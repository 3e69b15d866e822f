"""Validation of any trajectory: path deviation and orientation, per-sample TCP caps, and the
nearest-point search it relies on."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.motion.deviation import path_deviation
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.motion.plan import plan_tool_path
from drapecell.core.motion.surface_path import line_path
from drapecell.core.motion.trajectory import Trajectory
from drapecell.core.motion.validate import validate_trajectory

from .conftest import seed_facing


def _brute_force_distance(points, polyline):
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    lam = np.clip(np.einsum("kmj,mj->km", points[:, None] - a[None], ab) / np.einsum("mj,mj->m", ab, ab), 0, 1)
    closest = a[None] + lam[..., None] * ab[None]
    return np.linalg.norm(points[:, None] - closest, axis=2).min(axis=1)


def test_path_deviation_matches_brute_force():
    rng = np.random.default_rng(11)
    t = np.linspace(0.0, 2 * np.pi, 300)
    polyline = np.stack([np.cos(t), np.sin(2 * t) * 0.5, 0.1 * t], axis=1)
    points = polyline[rng.integers(0, 300, 500)] + rng.normal(0.0, 0.01, (500, 3))
    np.testing.assert_allclose(path_deviation(points, polyline).distance, _brute_force_distance(points, polyline), atol=1e-12)
    # a single segment, and a single point
    seg = polyline[[0, -1]]
    np.testing.assert_allclose(path_deviation(points, seg).distance, _brute_force_distance(points, seg), atol=1e-12)
    np.testing.assert_allclose(path_deviation(points, polyline[:1]).distance, np.linalg.norm(points - polyline[0], axis=1))


@pytest.fixture(scope="module")
def stroke(ur10, ur10_ik):
    path = line_path([0.7, -0.15, 0.0], [0.7, 0.15, 0.0], [0.0, 0.0, 1.0], tilt_rad=0.2)
    return plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)


def test_planned_stroke_passes_and_an_offset_one_fails_at_the_right_sample(ur10, stroke):
    traj = stroke.trajectory
    reference = stroke.tool_path.T
    ok = validate_trajectory(traj, traj.limits, robot=ur10, reference_path=reference)
    assert ok.ok and {"path deviation", "path orientation"} <= {c.name for c in ok.checks}
    # the reference moved 2 mm sideways from sample 0 on: every sample deviates by 2 mm
    shifted = reference.copy()
    shifted[:, 1, 3] += 0.002
    report = validate_trajectory(traj, traj.limits, robot=ur10, reference_path=shifted[:, :3, 3])
    check = next(c for c in report.checks if c.name == "path deviation")
    assert not check.ok and check.worst == pytest.approx(0.002, abs=2e-4)
    assert "path orientation" not in {c.name for c in report.checks}  # positions only: no orientation check
    # a reference that turns the tool by 2° about its own axis
    c, s = np.cos(np.radians(2)), np.sin(np.radians(2))
    turned = reference @ np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    report = validate_trajectory(traj, traj.limits, robot=ur10, reference_path=turned)
    check = next(c for c in report.checks if c.name == "path orientation")
    assert not check.ok and check.worst == pytest.approx(np.radians(2), rel=1e-3)


def test_reference_samples_limit_the_deviation_check_to_the_stroke(ur10, stroke):
    traj = stroke.trajectory
    home = traj.q[0] + np.array([0.3, -0.2, 0.1, 0.0, 0.2, 0.0])
    free = rest_to_rest(home, traj.q[0], traj.limits, traj.dt)
    whole = free.then(traj)
    reference = stroke.tool_path.T
    everything = validate_trajectory(whole, whole.limits, robot=ur10, reference_path=reference)
    assert not everything.ok and everything.failures[0].name == "path deviation"
    assert everything.failures[0].sample < free.samples
    stroke_only = slice(free.samples - 1, None)
    report = validate_trajectory(whole, whole.limits, robot=ur10, reference_path=reference, reference_samples=stroke_only)
    assert report.ok, report.first_failure()


def test_per_sample_tcp_caps(ur10, stroke):
    traj = stroke.trajectory
    assert validate_trajectory(traj, traj.limits, robot=ur10, tcp_speed_limit=stroke.tcp_speed_limit).ok
    assert not validate_trajectory(traj, traj.limits, robot=ur10, tcp_speed_limit=0.1).ok  # contact runs at 0.25
    caps = stroke.tcp_speed_limit.copy()
    mid = traj.samples // 2
    caps[mid - 5 : mid + 5] = 0.05  # a step is held to the larger cap of its two ends
    report = validate_trajectory(traj, traj.limits, robot=ur10, tcp_speed_limit=caps)
    failure = report.failures[0]
    assert failure.name == "TCP speed" and mid - 4 <= failure.sample <= mid + 4 and failure.limit == 0.05


def test_recorded_trajectory_with_a_jump_fails_continuity(ur10, stroke):
    traj = stroke.trajectory
    q = traj.q.copy()
    q[500:, 2] += 0.01  # a 10 mrad step in the elbow, as a dropped sample would make
    recorded = Trajectory(traj.joint_names, traj.dt, q, traj.dq, traj.ddq, traj.limits)
    report = validate_trajectory(recorded, recorded.limits, robot=ur10, reference_path=stroke.tool_path.T)
    names = {c.name for c in report.failures}
    assert "position continuity" in names
    assert next(c for c in report.failures if c.name == "position continuity").sample == 500
