"""The safety monitor's contact-tool speed cap watches every face of a combined tool."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.robot import load_robot
from drapecell.plugins.tools import combined
from drapecell.core.safety.monitor import fastest_point_speed


def test_a_wrist_turn_moves_the_combined_tools_side_faces_though_not_its_flange_axis():
    robot = load_robot("ur10")
    faces = np.array([f.tcp_from_flange[:3, 3] for f in combined().faces])
    q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    dq = np.zeros(6)
    dq[5] = 1.0  # wrist 3 at 1 rad/s: the flange axis stands still, a face 0.147 m off it moves at 0.147 m/s
    stamp_only = faces[[2]]  # the stamp lies on the flange axis
    assert fastest_point_speed(robot, stamp_only, q, dq) == pytest.approx(0.0, abs=1e-3)
    off_axis = max(np.hypot(*p[:2]) for p in faces)
    assert fastest_point_speed(robot, faces, q, dq) == pytest.approx(off_axis, rel=1e-3)
