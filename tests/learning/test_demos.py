"""The expert model: the right tool per feature, on the surface while stroking, human-like speeds."""

from __future__ import annotations

import numpy as np
import pytest
from drapecell.core.learning.demos import (
    EXPERT_TOOL,
    FPS,
    Surface,
    default_tools,
    load_mould,
    mould_features,
    plan_demonstration,
)


@pytest.fixture(scope="module")
def tray():
    mesh = load_mould("tray")
    return Surface(mesh), mould_features("tray")


def test_expert_takes_the_papers_tool_and_stays_on_the_surface(tray):
    surface, features = tray
    tools = default_tools()
    rng = np.random.default_rng(4)
    for feature in features:
        demo = plan_demonstration("tray", feature, surface, tools, rng, n_frames=60, combined_share=0.0)
        assert demo.tool.kind == EXPERT_TOOL[feature.kind] == demo.face
        p = demo.T_world_tcp[:, :3, 3]
        on, normal = surface.closest(p)
        gap = np.einsum("ij,ij->i", p - on, normal)
        stroking = (demo.t > demo.style.approach_s + 0.05) & (demo.t < demo.t[-1] - demo.style.retract_s - 0.3)
        assert stroking.sum() > 5
        assert np.all(np.abs(gap[stroking]) < 0.006)  # pressed on (≤ 2 mm) plus tremor and wander
        assert gap[0] > 0.08  # starts in the air above it
        speed = np.linalg.norm(np.diff(p, axis=0), axis=1) * FPS
        assert speed.max() < 1.0  # lifting away fast, like a hand
        # stroking: the min-jerk peak of at most 0.15 m/s average (1.875 × 0.15) plus tremor (2π · 12 Hz · 1 mm per sine)
        assert speed[stroking[1:]].max() < 1.875 * 0.15 + 2 * np.sqrt(3) * 2 * np.pi * 12 * 0.001 * 0.5 + 0.01
        # the flange is where the tool's TCP offset puts it
        assert np.allclose(demo.T_world_flange @ demo.tool.T_flange_tcp[demo.face], demo.T_world_tcp)


def test_demonstrations_vary_like_people(tray):
    surface, features = tray
    tools = default_tools()
    rng = np.random.default_rng(0)
    demos = [plan_demonstration("tray", features[0], surface, tools, rng, n_frames=30) for _ in range(6)]
    speeds = {round(d.style.speed_m_s, 3) for d in demos}
    assert len(speeds) == 6 and not np.allclose(demos[0].T_world_tcp, demos[1].T_world_tcp)
