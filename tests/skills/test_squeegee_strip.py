"""The squeegee's strokes across a narrow strip: each as long as the strip reaches under the
blade's whole width, where the strip's border with a neighbouring feature is jagged (a fillet's
band takes a facet of the floor here and leaves it to the strip there, as on a C channel's floor
read from STEP)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from drapecell.core.contact.collision import MouldDistance
from drapecell.core.contact.strokes import Workspace
from drapecell.core.geometry.mesh import Mesh

CELL_M = 0.005
WIDTH, OVERLAP = 0.03, 0.25  # the combined tool's blade


def floor_with_a_jagged_strip():
    """A flat 0.3 × 0.06 m floor of 5 mm cells; the strip is the cells nearer y = 0 than 30 mm, or
    40 mm in every other pair of columns (10 mm teeth); the rest is the neighbour's."""
    nx, ny = 61, 13
    x, y = np.linspace(0.0, 0.3, nx), np.linspace(0.0, 0.06, ny)
    X, Y = np.meshgrid(x, y, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
    faces = np.r_[np.c_[a.ravel(), b.ravel(), c.ravel()], np.c_[a.ravel(), c.ravel(), d.ravel()]]
    col, row = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
    rows_in = np.where((col // 2) % 2 == 0, 6, 8)  # 30 or 40 mm of the strip across
    mine = np.tile((row < rows_in).ravel(), 2)
    mesh = Mesh(v, faces, "floor")
    tri = v[faces[mine]]
    area = SimpleNamespace(
        id="area-0",
        faces=np.flatnonzero(mine),
        axes=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
        normal=np.array([0.0, 0.0, 1.0]),
        centroid=tri.mean(axis=1).mean(axis=0),
    )
    ws = Workspace(SimpleNamespace(mould=SimpleNamespace(mesh=mesh)), MouldDistance(mesh), None, 0.25)
    return ws, area


def test_a_stroke_across_a_strip_runs_as_far_as_the_strip_reaches_under_the_whole_blade():
    from drapecell.skills.squeegee import PROFILE_STEP_M, strip_lines

    ws, area = floor_with_a_jagged_strip()
    lines = strip_lines(ws, area, WIDTH, OVERLAP, "test")
    assert len(lines) >= 10
    centroids = ws.samples(area).points
    for points, _ in lines:
        s = points[:, 0].mean()
        under = np.abs(centroids[:, 0] - s) < WIDTH / 2  # the strip's faces under the blade
        y = points[:, 1]
        assert y.min() <= centroids[under, 1].min() + PROFILE_STEP_M
        # to the farthest tooth under the blade, not where its middle leaves the strip
        assert y.max() >= centroids[under, 1].max() - PROFILE_STEP_M, f"the stroke at x = {s:.3f} m stops at y = {y.max():.3f} m"
        assert y.max() <= centroids[under, 1].max() + CELL_M  # and no farther than the strip there
        d, _, _ = ws.mould.query(points)
        assert np.abs(d).max() < 1e-6  # on the surface
