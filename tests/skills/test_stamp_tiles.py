"""The stamp's tile cover of a flat area: a plate round a bump (a flange ring round a dome)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drapecell.core.contact import stamp_tiles as tiles

HALF = 0.2  # the plate is 0.4 × 0.4 m
BUMP_R = 0.09  # a bump rises inside this radius
LENGTH, WIDTH, OVERLAP = 0.054, 0.05, 0.15


def bump_height(x, y):
    r = np.hypot(x, y)
    return np.where(r < BUMP_R, 0.04 * (1.0 - (r / BUMP_R) ** 2) ** 2, 0.0)


def plate_with_bump(n: int = 161):
    x = np.linspace(-HALF, HALF, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    Z = bump_height(X, Y)
    v = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    flat = np.flatnonzero(np.all(v[faces, 2] < 1e-9, axis=1))
    return v, faces, flat


@pytest.fixture(scope="module")
def laid():
    v, faces, flat = plate_with_bump()
    raster = tiles.plane_raster(v, faces, flat, np.zeros(3), np.eye(3)[:2], np.array([0.0, 0.0, 1.0]), reach=WIDTH)
    chosen, share = tiles.cover(raster, LENGTH, WIDTH, OVERLAP)
    return raster, chosen, share


def test_the_tiles_cover_the_ring_and_none_lands_on_the_bump(laid):
    raster, chosen, share = laid
    assert share > 0.99
    for t in chosen:
        foot = tiles._footprint(t.centre_uv, t.roll_uv, LENGTH, WIDTH, 0.001)
        # faces rising less than half a millimetre above the plane are no obstacle; a pixel's slack
        assert bump_height(*foot.T).max() < 0.0007
        line = tiles._footprint(t.centre_uv, t.roll_uv, LENGTH, 0.0, 0.001)
        assert np.all(np.abs(line) <= HALF + 0.002)  # the roll line stays on the plate (the sides may overhang its rim)


def test_tiles_beside_the_bump_roll_round_it(laid):
    _, chosen, _ = laid
    ring = [t for t in chosen if abs(np.hypot(*t.centre_uv) - (BUMP_R + WIDTH / 2)) < 0.004]
    assert len(ring) >= 0.8 * 2 * math.pi * (BUMP_R + WIDTH / 2) / LENGTH  # round the whole border
    for t in ring:
        radial = t.centre_uv / np.linalg.norm(t.centre_uv)
        assert abs(float(radial @ t.roll_uv)) < math.sin(math.radians(10))


def test_the_cover_takes_not_many_more_tiles_than_rows_over_the_whole_plate(laid):
    _, chosen, _ = laid
    rows = lambda size: math.ceil((2 * HALF - size) / (size * (1 - OVERLAP))) + 1
    # as if there were no bump: the ring round it and the fill-ins beside it cost under a quarter more
    assert len(chosen) <= 1.25 * rows(LENGTH) * rows(WIDTH)


def test_candidates_judged_together_are_judged_as_one_by_one(laid):
    raster = laid[0]
    rng = np.random.default_rng(3)
    angles = rng.uniform(0, 2 * math.pi, 300)
    cands = [tiles.Tile(rng.uniform(-HALF, HALF, 2), np.array([math.cos(t), math.sin(t)])) for t in angles]
    together = tiles.feasible_many(raster, cands, LENGTH, WIDTH)
    assert together.tolist() == [tiles.feasible(raster, t, LENGTH, WIDTH) for t in cands]
    assert 0 < together.sum() < len(cands)  # both verdicts occur
    c = np.array([t.centre_uv for t in cands[:5]])
    r = np.array([t.roll_uv for t in cands[:5]])
    many = tiles._footprints(c, r, LENGTH, WIDTH, tiles.PIXEL_M / 2)
    for k, t in enumerate(cands[:5]):
        assert np.array_equal(many[k], tiles._footprint(t.centre_uv, t.roll_uv, LENGTH, WIDTH, tiles.PIXEL_M / 2))
