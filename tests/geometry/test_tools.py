"""Tool specs: the papers' numbers, frames that are rigid, and limits within the collaborative caps."""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.limits import COLLABORATIVE_MAX_FORCE_N, COLLABORATIVE_TCP_SPEED_M_S
from drapecell.core.tools import RollerSpec, SuctionGridSpec, ToolLimits, tcp_offset


def test_builtin_tools_are_offered_by_name(host):
    offered = host.offered("tool")
    assert set(offered) == {"squeegee", "roller", "stamp", "combined", "suction_grid"}
    assert {f.kind for f in offered["combined"].faces} == {"squeegee", "roller", "stamp"}


def test_suction_grid_defaults_are_flexdrapers(host):
    grid = host.offered("tool")["suction_grid"]
    assert (grid.cols, grid.rows) == (12, 10)
    assert grid.pitch_m == pytest.approx(0.110) and grid.stroke_m == pytest.approx(0.150)
    assert grid.span_m == pytest.approx((1.21, 0.99))
    cups = grid.cup_positions()
    assert cups.shape == (120, 3)
    assert np.allclose(cups.mean(axis=0), 0.0)


def test_contact_tools_respect_the_collaborative_caps(host):
    for tool in host.offered("tool").values():
        for t in getattr(tool, "faces", (tool,)):
            T = t.tcp_from_flange
            assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
            if t.contact:
                assert t.limits.max_speed_m_s <= COLLABORATIVE_TCP_SPEED_M_S
                assert t.limits.max_force_n <= COLLABORATIVE_MAX_FORCE_N


def test_a_contact_tool_above_the_caps_is_refused():
    with pytest.raises(ValueError, match="collaborative cap"):
        RollerSpec("hard", 0.01, 0.03, tcp_offset(0.1), ToolLimits(0.2, COLLABORATIVE_MAX_FORCE_N + 1))
    with pytest.raises(ValueError, match="rigid transform"):
        RollerSpec("bent", 0.01, 0.03, np.diag([2.0, 1, 1, 1]), ToolLimits(0.1, 10))
    with pytest.raises(ValueError, match="positive"):
        RollerSpec("flat", 0.0, 0.03, tcp_offset(0.1), ToolLimits(0.1, 10))
    with pytest.raises(ValueError, match="2 × 2"):
        SuctionGridSpec("one", rows=1)
