"""ArUco: each tool's marker, rendered at full D455 resolution, gives its identity and flange pose.

A small marker seen face-on has the planar pose ambiguity (tilt errors up to 28° were
measured from the corners alone); with the aligned depth image the marker's plane picks and
corrects IPPE's pose, which these tests hold to a few millimetres and degrees over tilts 0–60°
and camera distances 0.6–1 m."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.learning.demos import default_tools, demo_renderer, load_mould
from drapecell.core.perception.aruco import DepthView, _inside_convex, detect_tools, fit_on_plane, onto_plane, pose_error
from drapecell.core.perception.camera_model import d455_color
from drapecell.core.perception.scene import marker_corners


@pytest.fixture(scope="module")
def renderer():
    return demo_renderer(load_mould("tray"), seed=2)


def tilted_flange(tilt_deg: float, yaw_rad: float, height_m: float) -> np.ndarray:
    """A tool pointing down, turned by ``yaw_rad``, leant by ``tilt_deg`` (its marker, facing up,
    tilts as much), its flange ``height_m`` above the tray."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    Rz = np.array([[np.cos(yaw_rad), -np.sin(yaw_rad), 0], [np.sin(yaw_rad), np.cos(yaw_rad), 0], [0, 0, 1]])
    a = np.radians(tilt_deg)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    T[:3, :3] = Rz @ T[:3, :3] @ Ry
    T[:3, 3] = (0.05, -0.03, height_m)
    return T


def look(renderer, tool, T):
    """(with depth, corners only) detections of one rendered frame."""
    frame = renderer.render([tool.mesh.transformed(T)])
    depth = DepthView(frame.depth, renderer.depth_intrinsics, renderer.T_depth_color, renderer.depth_scale)
    tools = {t.marker_id: t for t in default_tools().values()}
    return tuple(detect_tools(frame.color, renderer.color_intrinsics, renderer.T_world_color, tools, d) for d in (depth, None))


@pytest.mark.parametrize("name", ["squeegee", "roller", "stamp", "combined"])
def test_marker_seen_face_on_gives_tool_identity_and_pose(renderer, name):
    tool = default_tools()[name]
    T = tilted_flange(0.0, 0.4, 0.2)
    found, _ = look(renderer, tool, T)
    assert [m.tool for m in found] == [name]
    dt, dr = pose_error(found[0].T_world_flange, T)
    assert dt < 0.006 and np.degrees(dr) < 3.0, (dt, np.degrees(dr))
    assert found[0].reprojection_px < 1.0 and found[0].depth_points > 300


def test_pose_error_over_tilts_and_distances(renderer):
    """Tilts 0–60° at flange heights 0.35, 0.2 and 0.05 m (marker about 0.6, 0.8 and 0.95 m from
    the camera), the tool turned two ways: the worst error with depth within bounds, and far
    under the corners' alone (the face-on ambiguity is in the sweep)."""
    tool = default_tools()["squeegee"]
    depth_err, corner_err = [], []
    poses = [(h, tilt, yaw) for h in (0.35, 0.2, 0.05) for tilt in (0.0, 30.0, 60.0) for yaw in (0.4,)]
    poses += [(0.35, 60.0, 2.0), (0.05, 0.0, 2.0)]
    for h, tilt, yaw in poses:
        T = tilted_flange(tilt, yaw, h)
        with_depth, corners_only = look(renderer, tool, T)
        if not with_depth:
            continue  # a steep marker near the image's edge may go unseen; counted below
        dt, dr = pose_error(with_depth[0].T_world_flange, T)
        depth_err.append((dt, np.degrees(dr), tilt))
        corner_err.append(np.degrees(pose_error(corners_only[0].T_world_flange, T)[1]))
    assert len(depth_err) >= len(poses) - 1
    e = np.asarray(depth_err)
    upto30 = e[e[:, 2] <= 30]
    assert upto30[:, 0].max() < 0.006 and upto30[:, 1].max() < 3.0, upto30
    assert e[:, 0].max() < 0.012 and e[:, 1].max() < 6.0, e
    assert max(corner_err) > 3 * e[:, 1].max(), (corner_err, e)


def test_onto_plane_turns_the_normal_and_keeps_the_line_of_sight():
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, :3] = np.linalg.qr(rng.normal(size=(3, 3)))[0] * np.array([1, 1, 1])
    if np.linalg.det(T[:3, :3]) < 0:
        T[:3, 0] *= -1
    T[:3, 3] = (0.1, -0.05, 0.8)
    n = np.array([0.1, 0.2, -1.0])
    n /= np.linalg.norm(n)
    point = np.array([0.0, 0.0, 0.75])
    out = onto_plane(T, n, point)
    assert np.allclose(out[:3, 2], n)
    assert np.isclose((out[:3, 3] - point) @ n, 0.0)
    assert np.allclose(np.cross(out[:3, 3], T[:3, 3]), 0.0, atol=1e-12)  # same ray through the camera
    assert np.allclose(out[:3, :3].T @ out[:3, :3], np.eye(3))


def test_fit_on_plane_recovers_a_pose_from_exact_corners_and_plane():
    intr = d455_color()
    T = np.eye(4)
    a = np.radians(50.0)
    T[:3, :3] = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]]) @ np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (0.05, -0.02, 0.7)
    obj = marker_corners(0.07)
    cam = obj @ T[:3, :3].T + T[:3, 3]
    img = np.column_stack([cam[:, 0] / cam[:, 2] * intr.fx + intr.cx, cam[:, 1] / cam[:, 2] * intr.fy + intr.cy])
    out = fit_on_plane(obj, img, intr, T[:3, 2], T[:3, 3], fallback=np.eye(4))
    dt, dr = pose_error(out, T)
    assert dt < 1e-9 and dr < 1e-7


def test_inside_convex_either_winding():
    quad = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]])
    p = np.array([[1.0, 0.5], [3.0, 0.5], [np.nan, 0.5]])
    assert _inside_convex(p, quad).tolist() == [True, False, False]
    assert _inside_convex(p, quad[::-1]).tolist() == [True, False, False]
