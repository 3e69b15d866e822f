"""Surface paths: positions on or in the surface, tool frames from normal and stroke, approach and
retract, smoothness, and errors that name the input point."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drapecell.core.errors import PlanningError
from drapecell.core.motion.surface_path import APPROACH, CONTACT, RETRACT, line_path, surface_path


def _angles_between(R: np.ndarray) -> np.ndarray:
    """Rotation angle between neighbouring frames [rad]."""
    rel = np.einsum("kji,kjl->kil", R[:-1], R[1:])
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))


def test_line_frames_follow_normal_and_stroke():
    path = line_path([0.6, -0.2, 0.0], [0.6, 0.2, 0.0], [0.0, 0.0, 1.0], clearance=0.0)
    R = path.T[:, :3, :3]
    np.testing.assert_allclose(R[:, :, 2], np.tile([0.0, 0.0, -1.0], (path.points, 1)), atol=1e-12)  # z into surface
    np.testing.assert_allclose(R[:, :, 0], np.tile([0.0, 1.0, 0.0], (path.points, 1)), atol=1e-12)  # x along stroke
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert np.all(path.kind == CONTACT)
    np.testing.assert_allclose(path.positions[[0, -1]], [[0.6, -0.2, 0.0], [0.6, 0.2, 0.0]], atol=1e-12)


def test_depth_presses_along_the_inward_normal_and_spacing_is_even():
    normal = np.array([0.0, -1.0, 1.0]) / np.sqrt(2.0)  # a 45° slope
    path = line_path([0.5, 0.0, 0.0], [0.8, 0.0, 0.0], normal, depth=0.003, clearance=0.0, spacing=0.002)
    offset = path.positions - np.array([[0.5, 0.0, 0.0]])
    np.testing.assert_allclose(offset @ normal, -0.003, atol=1e-12)
    steps = np.linalg.norm(np.diff(path.positions, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.3 / (path.points - 1), rtol=1e-9)
    assert steps.max() <= 0.002 + 1e-12


def test_tilt_leans_the_flange_ahead_and_yaw_turns_about_the_normal():
    tilt = np.radians(20.0)
    path = line_path([0.6, 0.0, 0.0], [0.9, 0.0, 0.0], [0.0, 0.0, 1.0], tilt_rad=tilt, clearance=0.0)
    z = path.T[0, :3, 2]
    # the tool axis points down and backwards: the flange (at -z from the TCP) is ahead along +x
    np.testing.assert_allclose(z, [-np.sin(tilt), 0.0, -np.cos(tilt)], atol=1e-12)
    yawed = line_path([0.6, 0.0, 0.0], [0.9, 0.0, 0.0], [0.0, 0.0, 1.0], yaw_rad=np.pi / 2, clearance=0.0)
    np.testing.assert_allclose(yawed.T[0, :3, 0], [0.0, 1.0, 0.0], atol=1e-12)  # x now across the stroke
    np.testing.assert_allclose(yawed.T[0, :3, 2], [0.0, 0.0, -1.0], atol=1e-12)


def test_approach_and_retract_along_the_normal_at_clearance_with_stops_at_the_corners():
    path = line_path([0.6, -0.1, 0.0], [0.6, 0.1, 0.0], [0.0, 0.0, 1.0], clearance=0.05, spacing=0.002)
    kinds = path.kind
    assert kinds[0] == APPROACH and kinds[-1] == RETRACT
    first_contact = int(np.flatnonzero(kinds == CONTACT)[0])
    last_contact = int(np.flatnonzero(kinds == CONTACT)[-1])
    np.testing.assert_array_equal(path.stops, [0, first_contact, last_contact, path.points - 1])
    np.testing.assert_allclose(path.positions[0], [0.6, -0.1, 0.05], atol=1e-12)
    np.testing.assert_allclose(path.positions[-1], [0.6, 0.1, 0.05], atol=1e-12)
    # approach is straight down with the first contact orientation
    np.testing.assert_allclose(path.positions[:first_contact, :2], np.tile([0.6, -0.1], (first_contact, 1)), atol=1e-12)
    np.testing.assert_allclose(
        path.T[:first_contact, :3, :3], np.repeat(path.T[first_contact : first_contact + 1, :3, :3], first_contact, 0)
    )
    assert np.all(np.diff(path.s) > 0) and np.isclose(path.length, 0.3)


def test_curve_on_a_cylinder_stays_on_the_surface_and_is_smooth():
    # a helix-like stroke over a cylinder of radius 0.3 about the x axis, normals radial
    radius = 0.3
    u = np.linspace(0.0, 1.0, 25)
    angle = -0.6 + 1.2 * u
    points = np.stack([0.2 * u, radius * np.sin(angle), radius * np.cos(angle)], axis=1)
    normals = np.stack([np.zeros_like(u), np.sin(angle), np.cos(angle)], axis=1)
    T_world_mould = np.eye(4)
    T_world_mould[:3, :3] = Rotation.from_euler("z", 0.4).as_matrix()
    T_world_mould[:3, 3] = [0.7, 0.1, -0.3]
    path = surface_path(points, normals, T_world_mould=T_world_mould, depth=0.002, clearance=0.0, spacing=0.002)
    local = (path.positions - T_world_mould[:3, 3]) @ T_world_mould[:3, :3]
    np.testing.assert_allclose(np.hypot(local[:, 1], local[:, 2]), radius - 0.002, atol=2e-5)
    z_local = path.T[:, :3, 2] @ T_world_mould[:3, :3]
    radial = np.stack([np.zeros(path.points), local[:, 1], local[:, 2]], axis=1)
    radial /= np.linalg.norm(radial, axis=1, keepdims=True)
    np.testing.assert_allclose(z_local, -radial, atol=1e-4)  # tool axis along the inward normal
    # continuity: neighbouring frames differ by a small rotation, with no sudden change
    angles = _angles_between(path.T[:, :3, :3])
    assert angles.max() < 0.01
    assert np.abs(np.diff(angles)).max() < 1e-4


def test_smoothing_pulls_a_jagged_polyline_onto_a_smooth_curve():
    rng = np.random.default_rng(3)
    x = np.linspace(0.5, 0.9, 60)
    exact = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    noisy = exact + np.concatenate([np.zeros((60, 1)), rng.normal(0.0, 2e-4, (60, 1)), np.zeros((60, 1))], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (60, 1))
    rough = surface_path(noisy, normals, clearance=0.0)
    smooth = surface_path(noisy, normals, clearance=0.0, smoothing=2e-4)
    turn_rough = _angles_between(rough.T[:, :3, :3]).max()
    turn_smooth = _angles_between(smooth.T[:, :3, :3]).max()
    assert turn_smooth < 0.2 * turn_rough
    assert np.abs(smooth.positions[:, 1]).max() < 4e-4


def test_flipped_normal_is_reported_at_its_input_point():
    points = np.stack([np.linspace(0.5, 0.8, 10), np.zeros(10), np.zeros(10)], axis=1)
    normals = np.tile([0.0, 0.0, 1.0], (10, 1))
    normals[6] = [0.0, 0.0, -1.0]
    with pytest.raises(PlanningError, match="flipped") as info:
        surface_path(points, normals)
    assert info.value.index == 6


def test_stroke_along_the_normal_has_no_direction():
    with pytest.raises(PlanningError, match="no stroke direction") as info:
        line_path([0.6, 0.0, 0.0], [0.6, 0.0, 0.1], [0.0, 0.0, 1.0], clearance=0.0)
    assert info.value.index == 0


@pytest.mark.parametrize(
    "points, normals, message",
    [
        (np.zeros((1, 3)), np.zeros((1, 3)), "at least 2 points"),
        (np.zeros((3, 3)), np.tile([0.0, 0.0, 1.0], (3, 1)), "2 distinct points"),
        (np.zeros((3, 3)) + [[0, 0, 0], [1, 0, 0], [2, 0, 0]], np.zeros((3, 3)), "zero length"),
        (np.array([[0, 0, 0], [np.nan, 0, 0]], float), np.tile([0.0, 0.0, 1.0], (2, 1)), "not finite"),
    ],
)
def test_bad_input_is_refused(points, normals, message):
    with pytest.raises(PlanningError, match=message):
        surface_path(points, normals)
