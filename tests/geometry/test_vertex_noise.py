"""The vertex noise a mesh is measured to carry, and what feature extraction does with it.

Deterministic: seeded noise on a plate tessellated exactly flat (a 5 mm grid, and a fan of slivers
200 mm long beside it, as a decimation leaves on a plane).
"""

from __future__ import annotations

import numpy as np
import pytest

from drapecell.core.geometry.curvature import vertex_noise
from drapecell.core.geometry.examples import MOULDS, add_noise
from drapecell.core.geometry.features import extract_features
from drapecell.core.geometry.mesh import Mesh


def _plate(step: float = 0.005, n: int = 40) -> Mesh:
    """A 0.2 m square of right triangles ``step`` [m] apart, and beside it a 0.2 m fan of slivers."""
    xs = np.arange(n + 1) * step
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    v = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]

    def idx(i: int, j: int) -> int:
        return i * (n + 1) + j

    f = []
    for i in range(n):
        for j in range(n):
            a, b, c, d = idx(i, j), idx(i + 1, j), idx(i + 1, j + 1), idx(i, j + 1)
            f += [(a, b, c), (a, c, d)]
    side = n * step
    A, B = len(v), len(v) + 1
    v = np.vstack([v, [[2 * side, 0.0, 0.0], [2 * side, side, 0.0]]])
    f += [(idx(n, j), A, idx(n, j + 1)) for j in range(n)]
    f.append((idx(n, n), A, B))
    return Mesh(v, np.array(f, dtype=np.int64), "plate")


def _noise(mesh: Mesh) -> float:
    normals, areas = mesh.face_normals()
    return vertex_noise(mesh, normals, areas)


def test_an_exact_tessellation_reads_no_noise():
    assert _noise(_plate()) == 0.0
    # a curved one too: its facets turn by the tessellation, not by noise
    assert _noise(MOULDS["dome"](0.008).mesh) == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize("sigma", [5e-5, 1.5e-4, 3e-4])
def test_the_noise_read_follows_the_vertex_scatter(sigma):
    # the median of tilt × height / 2 reads about 0.6 σ of Gaussian noise per coordinate
    # (seeded: 0.030, 0.089, 0.177 mm): proportional to σ, which is what the ball is sized from
    got = _noise(add_noise(_plate(), sigma, seed=3))
    assert 0.45 * sigma <= got <= 0.8 * sigma


def test_a_noisy_plate_is_one_flat_area_and_no_edge():
    mesh = add_noise(_plate(), 1.5e-4, seed=3)
    features = extract_features(mesh)
    assert features.edges == []
    assert [a.kind for a in features.areas] == ["flat"]
    assert any("vertex scatter read" in n for n in features.notes)


def test_a_noisy_crease_stays_sharp_and_its_areas_keep_their_size():
    """The ball the normals are averaged over rounds a crease; it must still read as one sharp
    edge, its faces the ones its line runs through (the tray's rim, under 0.2 mm of noise)."""
    ex = MOULDS["tray"](0.006)
    features = extract_features(add_noise(ex.mesh, 2e-4, seed=7))
    rim = [e for e in features.edges if e.kind == "outside"]
    assert len(rim) == 1 and rim[0].sharp
    _, areas = ex.mesh.face_normals()
    assert areas[rim[0].faces].sum() <= 0.01 * areas.sum()
