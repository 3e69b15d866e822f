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
        foot = tiles.footprint(t.centre_uv, t.roll_uv, LENGTH, WIDTH, 0.001)
        # faces rising less than half a millimetre above the plane are no obstacle; a pixel's slack
        assert bump_height(*foot.T).max() < 0.0007
        line = tiles.footprint(t.centre_uv, t.roll_uv, LENGTH, 0.0, 0.001)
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
        assert np.array_equal(many[k], tiles.footprint(t.centre_uv, t.roll_uv, LENGTH, WIDTH, tiles.PIXEL_M / 2))


# --- a strip narrower than the tile beside a rising neighbour (a hat's wall above a fillet the
# person drapes): its border with the neighbour slants, as a CAD export's fan of slivers draws it
STRIP_LONG = 0.3
FAN_W, FAN_L = 0.05, 0.054  # the combined tool's stamp: 50 mm wide, 54 mm of roll


def slanted_strip(near: float = 0.033, far: float = 0.039):
    """A flat strip 0.3 m long, ``near`` wide at one end and ``far`` at the other (two slivers, no
    interior vertex), its long open side along y = 0; beyond its slanted side a face rising 20 mm
    (the neighbouring feature); the strip's faces are the first two."""
    v = np.array([[0, 0, 0], [STRIP_LONG, 0, 0], [STRIP_LONG, far, 0], [0, near, 0], [STRIP_LONG, 0.07, 0.02], [0, 0.07, 0.02]], float)
    faces = np.array([[0, 1, 2], [0, 2, 3], [3, 2, 4], [3, 4, 5]])
    centre = v[:4].mean(axis=0)
    return tiles.plane_raster(v, faces, np.array([0, 1]), centre, np.eye(3)[:2], np.array([0.0, 0.0, 1.0]), reach=0.25)


def credited_pixels(raster, chosen, length, width):
    """The pixels (H × W bool) the chosen tiles are credited with, as the cover credits them."""
    out = np.zeros(raster.inside.shape, dtype=bool)
    h, w = out.shape
    for t in chosen:
        rc = raster.pixel(tiles.footprint(t.centre_uv, t.roll_uv, length, width - 2 * tiles.COVER_MARGIN_M, tiles.PIXEL_M / 2))
        ok = (rc[:, 0] >= 0) & (rc[:, 0] < h) & (rc[:, 1] >= 0) & (rc[:, 1] < w)
        out[rc[ok, 0], rc[ok, 1]] = True
    return out


def a_tile_pressing(raster, uv, length, width):
    """Some feasible tile credited with the point ``uv``, by brute force (rolls 5° apart, the point
    at 9 × 9 places in the credited footprint), else None."""
    credited = width - 2 * tiles.COVER_MARGIN_M
    along = np.linspace(-length / 2 + 0.001, length / 2 - 0.001, 9)
    across = np.linspace(-credited / 2 + 0.0005, credited / 2 - 0.0005, 9)
    candidates = []
    for angle in np.radians(np.arange(0.0, 180.0, 5.0)):
        roll = np.array([math.cos(angle), math.sin(angle)])
        n = np.array([-roll[1], roll[0]])
        candidates += [tiles.Tile(uv - a * roll - b * n, roll) for a in along for b in across]
    ok = tiles.feasible_many(raster, candidates, length, width)
    return candidates[int(np.argmax(ok))] if ok.any() else None


def test_a_strip_narrower_than_the_tile_beside_a_rising_neighbour_is_covered_wherever_a_tile_can_press_it():
    from drapecell.core.contact.coverage import COVERAGE_RADIUS_M

    raster = slanted_strip()
    chosen, share = tiles.cover(raster, FAN_L, FAN_W, OVERLAP)
    # the rows across it are centred (their footprint on the neighbour) and the border tiles a
    # pixel onto the neighbour's staircase: the layouts' candidates alone left most of it bare
    assert share > 0.95
    assert all(tiles.feasible(raster, t, FAN_L, FAN_W) for t in chosen)  # no tile lands on the neighbour
    pressed = credited_pixels(raster, chosen, FAN_L, FAN_W)
    reach_px = int(COVERAGE_RADIUS_M / tiles.PIXEL_M)
    near = np.zeros_like(pressed)
    for dr in range(-reach_px, reach_px + 1):
        for dc in range(-reach_px, reach_px + 1):
            if math.hypot(dr, dc) <= reach_px:
                near |= np.roll(np.roll(pressed, dr, axis=0), dc, axis=1)
    rows, cols = np.nonzero(raster.well_inside & ~near)  # what coverage would find missed
    for r, c in zip(rows, cols):
        uv = raster.origin + np.array([c, r]) * tiles.PIXEL_M
        assert a_tile_pressing(raster, uv, FAN_L, FAN_W) is None, f"left at {np.round(uv * 1000, 1)} mm, where a tile can press"


def plate_with_a_slot(n: int = 101):
    """A 0.2 × 0.2 m grid, flat (the area) where y < 0.1 m and in a slot 20 mm wide and 40 mm deep
    beyond it (0.09 ≤ x ≤ 0.11 m), 20 mm higher everywhere else (a neighbouring feature)."""
    x = np.linspace(0.0, 0.2, n)
    X, Y = np.meshgrid(x, x, indexing="ij")
    low = (Y < 0.1 + 1e-9) | ((np.abs(X - 0.1) <= 0.01 + 1e-9) & (Y < 0.14 + 1e-9))
    v = np.c_[X.ravel(), Y.ravel(), np.where(low, 0.0, 0.02).ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    flat = np.flatnonzero(np.all(v[faces, 2] < 1e-9, axis=1))
    centre = np.array([0.1, 0.06, 0.0])
    return tiles.plane_raster(v, faces, flat, centre, np.eye(3)[:2], np.array([0.0, 0.0, 1.0]), reach=0.25), centre


def test_the_reach_is_what_a_tile_can_press_and_leaves_out_a_slot_narrower_than_the_tile():
    from drapecell.core.contact.stamp_reach import reach

    raster, centre = plate_with_a_slot()
    reached = reach(raster, FAN_L, FAN_W)
    rows, cols = np.nonzero(raster.well_inside)
    uv = raster.origin + np.stack([cols, rows], axis=1) * tiles.PIXEL_M
    xy = uv + centre[:2]
    deep = xy[:, 1] > 0.125  # more than a footprint's corner can poke into a 20 mm slot
    assert deep.sum() > 10 and not reached[rows[deep], cols[deep]].any()
    assert reached[rows[xy[:, 1] < 0.09], cols[xy[:, 1] < 0.09]].all()  # the plate, to its open rim
    # wherever brute force finds a tile pressing a pixel, the reach has it (within a pixel: the
    # brute force's rolls are 5° apart, the reach's a pixel's turn of a footprint's corner)
    rng = np.random.default_rng(0)
    slot = np.flatnonzero(xy[:, 1] > 0.095)
    for k in np.r_[rng.choice(slot, 40, replace=False), rng.choice(rows.size, 20, replace=False)]:
        found = a_tile_pressing(raster, uv[k], FAN_L, FAN_W)
        if found is not None:
            assert reached[rows[k] - 1 : rows[k] + 2, cols[k] - 1 : cols[k] + 2].any(), f"a tile presses {np.round(xy[k] * 1000)} mm"
        if deep[k]:
            assert found is None
    # the cover presses none of the slot's far end, and says so in its share
    chosen, share = tiles.cover(raster, FAN_L, FAN_W, OVERLAP)
    pressed = credited_pixels(raster, chosen, FAN_L, FAN_W)
    assert not pressed[rows[deep], cols[deep]].any() and share < 1.0
