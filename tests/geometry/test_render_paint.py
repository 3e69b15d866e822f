"""The analysis picture paints every face it covers and the frontmost face where faces overlap,
whatever the triangles' shapes (a CAD export's slivers as much as a near-uniform mesh)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.geometry.render import _painted


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _inside(xy: np.ndarray, tri: np.ndarray, margin: float) -> np.ndarray:
    """Which points lie inside the triangle by more than ``margin`` from each side (negative:
    within that much outside it). A painted face reaches 0.71 px past its outline (a sample in
    a pixel's corner) and one pixel more where a gap is filled, so 2.2 px bounds its spread."""
    a, b, c = tri
    area = _cross(b - a, c - a)
    inside = np.ones(len(xy), bool)
    for p, q in ((a, b), (b, c), (c, a)):
        edge = q - p
        inside &= np.sign(area) * _cross(edge, xy - p) / np.linalg.norm(edge) > margin
    return inside


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), sliver=st.floats(0.002, 1.0))
def test_every_covered_pixel_shows_the_frontmost_face(seed, sliver):
    rng = np.random.default_rng(seed)
    # two triangles sharing a side, one a sliver as thin as `sliver` of its length, 1 px to the unit
    base = rng.uniform([10, 10], [90, 70], (2, 2))
    tips = []
    for a, b in ((base[0], base[1]), (base[1], base[0])):
        normal = np.array([-(b - a)[1], (b - a)[0]])
        tips.append(0.5 * (a + b) + normal * rng.uniform(sliver, 1.0))
    xy = np.vstack([base, tips])
    faces = np.array([[0, 1, 2], [0, 1, 3]])
    order = np.array([1, 0]) if rng.random() < 0.5 else np.array([0, 1])  # back to front
    lo = xy.min(axis=0) - 3.0  # the picture holds every vertex, as the analysis picture does
    shape = tuple(int(n) for n in np.ceil(xy.max(axis=0) + 3.0 - lo)[::-1])
    face = _painted(xy, faces, order, lo, 1.0, shape)
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    centres = np.c_[cols.ravel() + 0.5, rows.ravel() + 0.5] + lo
    cover = [_inside(centres, xy[f], 1.0) for f in faces]
    front = order[-1]
    shown = face.ravel()
    assert (shown[cover[front]] == front).all()
    back = order[0]
    assert (shown[cover[back] & ~cover[front] & ~_inside(centres, xy[faces[front]], -2.2)] == back).all()
    assert (shown[~_inside(centres, xy[faces[0]], -2.2) & ~_inside(centres, xy[faces[1]], -2.2)] == -1).all()
