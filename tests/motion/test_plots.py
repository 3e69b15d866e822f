"""Plan pictures: written as PNGs without a display, with and without a robot and a mould."""

from __future__ import annotations

import numpy as np

from drapecell.core.motion.plan import plan_tool_path
from drapecell.core.motion.plots import write_motion_plots
from drapecell.core.motion.surface_path import line_path

from .conftest import seed_facing

PNG = b"\x89PNG\r\n\x1a\n"


def test_pictures_of_a_stroke_over_a_mould(tmp_path, ur10, ur10_ik):
    path = line_path([0.7, -0.1, 0.0], [0.7, 0.1, 0.0], [0.0, 0.0, 1.0])
    plan = plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    vertices = np.array([[0.6, -0.2, 0.0], [0.8, -0.2, 0.0], [0.8, 0.2, 0.0], [0.6, 0.2, 0.0]])
    triangles = np.array([[0, 1, 2], [0, 2, 3]])
    written = write_motion_plots(
        tmp_path / "plan",
        plan.trajectory,
        robot=ur10,
        tcp_speed_limit=plan.tcp_speed_limit,
        reference_path=plan.tool_path.T,
        mould_vertices=vertices,
        mould_triangles=triangles,
        prefix="stroke_",
    )
    assert [p.name for p in written] == ["stroke_joints.png", "stroke_tcp_speed.png", "stroke_tcp_path.png"]
    for p in written:
        data = p.read_bytes()
        assert data.startswith(PNG) and len(data) > 10_000


def test_joint_picture_only_without_a_robot(tmp_path, ur10, ur10_ik):
    path = line_path([0.7, -0.05, 0.0], [0.7, 0.05, 0.0], [0.0, 0.0, 1.0])
    plan = plan_tool_path(ur10, path, seed_facing(path.positions[0]), ik=ur10_ik)
    written = write_motion_plots(tmp_path, plan.trajectory)
    assert [p.name for p in written] == ["joints.png"]
