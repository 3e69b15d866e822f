"""Stroke seeds: a predicted path becomes a stroke along the surface (never into it), and the
touchdown evaluation scores the truth as right and standing still as wrong."""

from __future__ import annotations

import numpy as np
import pytest
from drapecell.core.learning.dataset import BuildConfig, build_dataset
from drapecell.core.learning.strokes import StrokeSeed, angle_deg, evaluate_touchdowns, stroke_seed, touchdown_frames
from hypothesis import given, settings
from hypothesis import strategies as st

UP = np.array([0.0, 0.0, 1.0])


def on_plane(p: np.ndarray) -> np.ndarray:
    """The closest points on the plane z = 0."""
    q = np.array(p, dtype=float)
    q[..., 2] = 0.0
    return q


def test_a_path_into_the_surface_is_no_stroke():
    path = np.array([[0.1, 0.2, 0.0 - 0.001 * k] for k in range(11)])
    seed = stroke_seed(path, UP, on_plane)
    assert seed.length_m == 0.0 and not seed.direction.any() and seed.normal_share == pytest.approx(1.0)
    assert angle_deg(seed, seed) == 180.0  # no direction agrees with nothing


@settings(max_examples=50, deadline=None)
@given(
    heading=st.floats(0.0, 2 * np.pi),
    travel=st.floats(0.002, 0.1),
    dive=st.floats(-0.02, 0.02),
    height=st.floats(0.0, 0.01),
)
def test_a_seed_runs_along_the_surface_in_the_paths_direction(heading, travel, dive, height):
    k = np.linspace(0.0, 1.0, 11)[:, None]
    u = np.array([np.cos(heading), np.sin(heading), 0.0])
    path = np.array([0.3, -0.1, height]) + k * (travel * u + dive * UP)
    seed = stroke_seed(path, UP, on_plane)
    assert np.all(seed.contact[:, 2] == 0.0)  # laid on the surface
    assert seed.direction @ UP == pytest.approx(0.0, abs=1e-12) and seed.direction @ u == pytest.approx(1.0)
    assert seed.length_m == pytest.approx(travel, rel=1e-9)
    assert seed.normal_share == pytest.approx(abs(dive) / np.hypot(travel, dive))
    turned = StrokeSeed(seed.start, -seed.direction, seed.length_m, seed.contact, seed.normal_share)
    assert angle_deg(seed, turned) == pytest.approx(180.0)


@pytest.fixture(scope="module")
def touchdowns(tmp_path_factory):
    path = tmp_path_factory.mktemp("strokes") / "td.h5"
    cfg = BuildConfig(
        train_moulds=(),
        test_mould="dome",
        recordings_per_mould=0,
        heldout_recordings=2,
        frames=40,
        points=64,
        resolution_scale=0.3,
        people=2,
    )
    build_dataset(path, cfg)
    return path


def test_touchdown_seeds_score_the_truth_right_and_stillness_wrong(touchdowns):
    frames = touchdown_frames(touchdowns)
    assert len(frames) == 2 and all(12 <= k <= 28 for k in frames.values())  # 0.4–0.8 s ±15 % at 30 fps
    res = evaluate_touchdowns(touchdowns, {})
    assert res.touchdowns >= 1 and res.expert_travel_mm > 5.0
    assert res.within["oracle (the truth)"] == 1.0 and res.median_angle_deg["oracle (the truth)"] == pytest.approx(0.0, abs=1e-3)
    assert res.within["identity"] == 0.0 and res.median_travel_mm["identity"] == 0.0
    with pytest.raises(ValueError, match="before its touchdown and 40 after"):
        evaluate_touchdowns(touchdowns, {}, horizon=40)
