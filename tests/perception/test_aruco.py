"""ArUco: each tool's marker, rendered at full D455 resolution, gives its identity and flange pose.

The tool leans 15° as a laminator holds it: a small marker seen exactly face-on has the planar
pose ambiguity (tilt errors up to about 20° were measured), which a lean resolves."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.learning.demos import default_tools, demo_renderer, load_mould
from drapecell.core.perception.aruco import detect_tools, pose_error


@pytest.fixture(scope="module")
def renderer():
    return demo_renderer(load_mould("tray"), seed=2)


@pytest.mark.parametrize("name", ["squeegee", "roller", "stamp", "combined"])
def test_marker_gives_tool_identity_and_pose(renderer, name):
    tools = default_tools()
    tool = tools[name]
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    yaw = 0.4
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    lean = np.radians(15.0)
    Ry = np.array([[np.cos(lean), 0, np.sin(lean)], [0, 1, 0], [-np.sin(lean), 0, np.cos(lean)]])
    T[:3, :3] = Rz @ T[:3, :3] @ Ry
    T[:3, 3] = (0.08, -0.03, 0.2)
    frame = renderer.render([tool.mesh.transformed(T)])
    found = detect_tools(frame.color, renderer.color_intrinsics, renderer.T_world_color,
                         {t.marker_id: t for t in tools.values()})
    assert [m.tool for m in found] == [name]
    dt, dr = pose_error(found[0].T_world_flange, T)
    assert dt < 0.02 and np.degrees(dr) < 4.0, (dt, np.degrees(dr))
    assert found[0].reprojection_px < 1.0
