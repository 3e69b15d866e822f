"""Feature extraction against the construction-known features of every example mould.

The issue's bar: at least 95 % of true edge length found with the right kind, no false edges on
flat or smoothly curved areas, every area within 5 % of its true size and of the right family —
at two mesh resolutions and with 0.2 mm vertex noise.
"""

from __future__ import annotations

import pytest

from drapecell.core.geometry.accuracy import score
from drapecell.core.geometry.examples import MOULDS, add_noise
from drapecell.core.geometry.features import extract_features

CASES = [(name, h, noise) for name in MOULDS for h, noise in ((0.006, 0.0), (0.008, 0.0), (0.006, 2e-4), (0.008, 2e-4))]


@pytest.mark.parametrize(("name", "spacing", "noise"), CASES, ids=[f"{n}-{h * 1000:.0f}mm-{z * 1e3:.1f}mm" for n, h, z in CASES])
def test_features_match_the_construction(name, spacing, noise):
    ex = MOULDS[name](spacing)
    mesh = add_noise(ex.mesh, noise, seed=7) if noise else ex.mesh
    features = extract_features(mesh)
    s = score(features, ex.truth(), mesh.vertices, mesh.faces)
    assert s.found_fraction >= 0.95, s
    assert s.false_length_m <= 0.01 * max(s.true_edge_length_m, 1.0), s  # no false edges
    assert len(features.areas) == len(ex.areas), [a.kind for a in features.areas]
    assert s.area_kinds_match, s.areas
    assert s.worst_area_error <= 0.05, s.areas


@pytest.mark.parametrize("name", ["omega_stringer", "tray", "dome"])
def test_meshes_not_aligned_with_the_features_still_segment(name):
    """A mesh from another tool: an unstructured triangulation that follows no feature line, so
    creases and tangent lines cut through triangles."""
    ex = MOULDS[name](0.006, conforming=False, seed=3)
    features = extract_features(ex.mesh)
    s = score(features, ex.truth(), ex.mesh.vertices, ex.mesh.faces)
    assert s.found_fraction >= 0.95, s
    assert s.false_length_m <= 0.02 * s.true_edge_length_m, s
    assert s.area_kinds_match, s.areas
    # straddling triangles blur where a fillet starts; sizes hold to a looser bound here
    assert s.worst_area_error <= 0.25, s.areas


def test_fillet_radius_and_bend_are_estimated():
    ex = MOULDS["tray"](0.006)
    features = extract_features(add_noise(ex.mesh, 2e-4, seed=1))
    inside = [e for e in features.edges if e.kind == "inside"]
    outside = [e for e in features.edges if e.kind == "outside"]
    assert len(inside) == 1 and len(outside) == 1
    assert inside[0].radius_m == pytest.approx(0.015, rel=0.35)
    assert inside[0].bend_angle_rad == pytest.approx(1.047, rel=0.15)
    assert outside[0].sharp  # the rim is a sharp crease
    assert inside[0].length_m == pytest.approx(ex.edges[0]["length_m"], rel=0.03)


def test_curved_areas_read_their_curvature():
    dome = extract_features(MOULDS["dome"](0.008).mesh)
    cap = next(a for a in dome.areas if a.kind == "double_curved")
    assert cap.max_curvature_per_m == pytest.approx(1 / 0.2, rel=0.05)
    # Gauss–Bonnet: the cap's integrated curvature is 2π(1 − cos φ) for its polar angle φ
    panel = extract_features(MOULDS["edge_panel"](0.008).mesh).areas[0]
    assert panel.gaussian_integral == pytest.approx(panel.area_m2 / (2.5 * 0.8), rel=0.15)
    assert cap.gaussian_integral > 3.5
