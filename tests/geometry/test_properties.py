"""Property tests: features do not depend on where the mould sits or how finely it is meshed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from drapecell.core.geometry.examples import MOULDS
from drapecell.core.geometry.features import extract_features

TRAY = MOULDS["tray"](0.01).mesh
BASE = extract_features(TRAY)


def _summary(f):
    return (sorted((e.kind, round(e.length_m, 2)) for e in f.edges), sorted((a.kind, a.area_m2) for a in f.areas))


@settings(max_examples=4, deadline=None)
@given(
    quat=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
    shift=st.lists(st.floats(-2, 2), min_size=3, max_size=3),
)
def test_features_are_invariant_to_the_moulds_pose(quat, shift):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat(quat).as_matrix()
    T[:3, 3] = shift
    moved = extract_features(TRAY.transformed(T))
    (edges0, areas0), (edges1, areas1) = _summary(BASE), _summary(moved)
    assert [k for k, _ in edges0] == [k for k, _ in edges1]
    assert np.allclose([l for _, l in edges0], [l for _, l in edges1], rtol=0.02)
    assert [k for k, _ in areas0] == [k for k, _ in areas1]
    # ball queries round differently in another frame, so the refitted fillet bands shift by a face or so
    assert np.allclose([a for _, a in areas0], [a for _, a in areas1], rtol=0.01)


@settings(max_examples=3, deadline=None)
@given(spacing_mm=st.floats(6.0, 10.0))
def test_edge_panel_reads_the_same_at_any_resolution(spacing_mm):
    f = extract_features(MOULDS["edge_panel"](spacing_mm / 1000).mesh)
    assert not f.edges
    (panel,) = f.areas
    assert panel.kind == "double_curved"
    assert panel.gaussian_integral == pytest.approx(BASE_PANEL.gaussian_integral, rel=0.05)
    assert panel.max_curvature_per_m == pytest.approx(1 / 0.8, rel=0.05)


BASE_PANEL = extract_features(MOULDS["edge_panel"](0.008).mesh).areas[0]
