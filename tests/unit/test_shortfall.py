"""A plan that leaves part of a feature it was given unpressed says so when it is planned: how
much, where, and beside which feature (and whose)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from drapecell.core.contact.collision import MouldDistance
from drapecell.core.contact.coverage import coverage, feature_samples
from drapecell.core.contact.shortfall import short_of_full, shortfall_text
from drapecell.core.contact.strokes import Workspace
from drapecell.core.geometry.mesh import Mesh


def plate_of_three_features():
    """A flat 0.2 × 0.1 m plate of 5 mm cells: area-0 below y = 40 mm, a band edge-0 up to 60 mm,
    area-1 beyond."""
    nx, ny = 41, 21
    x, y = np.linspace(0.0, 0.2, nx), np.linspace(0.0, 0.1, ny)
    X, Y = np.meshgrid(x, y, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    mesh = Mesh(v, faces, "plate")
    cy = v[faces].mean(axis=1)[:, 1]
    band = np.flatnonzero((cy >= 0.04) & (cy < 0.06))
    features = [
        SimpleNamespace(id="area-0", faces=np.flatnonzero(cy < 0.04)),
        SimpleNamespace(id="edge-0", faces=band, polylines=[np.array([[0, 0.05, 0], [0.2, 0.05, 0]])]),
        SimpleNamespace(id="area-1", faces=np.flatnonzero(cy >= 0.06)),
    ]
    ctx = SimpleNamespace(mould=SimpleNamespace(mesh=mesh))
    return Workspace(ctx, MouldDistance(mesh), SimpleNamespace(all=lambda: features), 0.25), features


def test_a_feature_left_short_beside_the_persons_feature_is_named_with_what_is_left_and_beside_what():
    ws, (area0, _, area1) = plate_of_three_features()
    mesh = ws.ctx.mould.mesh
    targets = {f.id: feature_samples(f, mesh) for f in (area0, area1)}
    # the strokes press all of area-1 and area-0 but its last 8 mm before the band
    a0 = targets["area-0"].points
    touched = np.vstack([a0[a0[:, 1] < 0.032], targets["area-1"].points])
    strokes = [SimpleNamespace(touched=SimpleNamespace(points=touched))]
    planned = {fid: coverage(s, touched).fraction for fid, s in targets.items()}
    assert planned["area-1"] == 1.0 and planned["area-0"] < 1.0
    short = short_of_full(ws, strokes, targets, planned, {"edge-0": "for the person"})
    assert set(short) == {"area-0"}
    left = ~coverage(targets["area-0"], touched).covered
    said = short["area-0"]
    assert said["samples_left"] == int(left.sum()) > 0 and said["samples"] == len(a0)
    assert abs(said["share_left"] - (1.0 - planned["area-0"])) < 1e-9
    assert said["first_left"][1] > 0.032
    assert set(said["beside"]) == {"edge-0"} and said["beside"]["edge-0"]["holder"] == "for the person"
    assert said["beside"]["edge-0"]["nearest_m"] < 0.008
    text = shortfall_text("area-0", said)
    assert text.startswith("area-0 planned to ") and "beside edge-0 (for the person, " in text and "100 %" not in text


def test_a_plan_that_presses_every_feature_it_was_given_says_nothing_more():
    ws, (area0, _, _) = plate_of_three_features()
    samples = feature_samples(area0, ws.ctx.mould.mesh)
    strokes = [SimpleNamespace(touched=SimpleNamespace(points=samples.points))]
    assert short_of_full(ws, strokes, {"area-0": samples}, {"area-0": 1.0}, {}) == {}
