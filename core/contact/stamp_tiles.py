"""Where the stamp's roll-off tiles go on a flat area: a greedy cover in the area's plane.

A grid of tiles laid over an area's bounding box fits a rectangle, not a flange ring round a dome
or a tray: tiles at a curved border either stop short of it (a strip left uncovered) or reach over
it and press into the rising fillet beside it (hundreds of newtons). Here the area and everything
around it are drawn into a raster in the area's plane, so each candidate tile can be judged by what
its footprint would cover and what it would land on:

- the roll line (the tile's middle, where the face first touches and rolls) lies on the area;
- no part of the footprint lands on another feature (a fillet, a wall) beyond ``BLOCKED_TOLERANCE_M``;
  overhanging the mesh's open rim is allowed, there is nothing there to press;
- tiles along the borders with other features come first (their roll direction along the
  border, their side on it), so a flange ring is followed round; then rows at the tiles' pitch
  along the area's long side; then a fine set for the gaps (see :func:`cover`); then, for what
  those layouts still leave, tiles found from the tile's own reach, any roll direction
  (``drapecell.core.contact.stamp_reach``: a strip narrower than the tile beside a rising
  neighbour, where every layout's tile lands on the neighbour);
- within each round tiles are chosen greedily by how much not yet covered area each adds; the
  planner then presses them from the area's centre outwards.

The cover is judged with a footprint narrowed by ``COVER_MARGIN_M`` on each side (the face's
flat sides; along the roll the face touches to the line's ends), so the contact model, which
decides the reported coverage, finds what the raster promised.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

PIXEL_M = 0.002
LATTICE_STEP_M = 0.012  # spacing of the fine candidates that close the gaps
BORDER_STEP_M = 0.008  # and of the fine border-following ones
COVER_MARGIN_M = 0.0015  # the footprint a tile is credited with is this much narrower on each side
BLOCKED_TOLERANCE_M = 0.001  # how far a footprint may reach over a neighbouring feature
MIN_GAIN_PIXELS = 1  # every pixel a round's feasible candidates reach is covered (the last are slivers at borders)


@dataclass
class Tile:
    centre_uv: np.ndarray  # (2,) in the area's plane [m]
    roll_uv: np.ndarray  # (2,) unit roll direction in the plane
    border_uv: np.ndarray | None = None  # (2,) along the nearest border with another feature, when one is near


@dataclass
class PlaneRaster:
    """The area (``inside``) and the other mesh faces (``blocked``) drawn into the area's plane."""

    origin: np.ndarray  # (2,) uv of pixel (0, 0)'s centre
    inside: np.ndarray  # H × W bool
    well_inside: np.ndarray  # H × W bool: ``inside`` less its border pixels (drawn polygons include pixels the faces only graze)
    blocked: np.ndarray  # H × W bool
    to_blocked: np.ndarray  # H × W signed distance to the blocked pixels [m] (< 0 inside them)

    def pixel(self, uv: np.ndarray) -> np.ndarray:
        return np.rint((uv - self.origin) / PIXEL_M).astype(int)[..., ::-1]  # (row, col)

    def lookup(self, grid: np.ndarray, uv: np.ndarray, outside):
        rc = self.pixel(uv)
        h, w = grid.shape
        ok = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        out = np.full(rc.shape[:-1], outside, dtype=grid.dtype)
        out[ok] = grid[rc[ok][:, 0], rc[ok][:, 1]]
        return out


def _fill(shape, triangles_px: np.ndarray) -> np.ndarray:
    import cv2

    image = np.zeros(shape, dtype=np.uint8)
    if len(triangles_px):
        cv2.fillPoly(image, list(np.rint(triangles_px).astype(np.int32)), 1)
    return image.astype(bool)


def plane_raster(
    vertices: np.ndarray, faces: np.ndarray, area_faces: np.ndarray, origin3: np.ndarray, axes: np.ndarray, normal: np.ndarray, reach: float
) -> PlaneRaster:
    """Rasterise the area and the other faces near its plane (within ``reach`` of it, above or below)."""
    import cv2

    uv_all = (vertices - origin3) @ axes.T
    height = (vertices - origin3) @ normal
    area_mask = np.zeros(len(faces), dtype=bool)
    area_mask[area_faces] = True
    uv_area = uv_all[faces[area_faces]].reshape(-1, 2)
    lo = uv_area.min(axis=0) - reach
    hi = uv_area.max(axis=0) + reach
    shape = tuple(int(v) for v in (np.ceil((hi - lo) / PIXEL_M)[::-1] + 1))
    tri_px = (uv_all[faces] - lo) / PIXEL_M  # F × 3 × 2, (u, v) = (x, y) image coordinates
    inside = _fill(shape, tri_px[area_mask])
    # other faces standing above the plane (a fillet rising, a wall); faces below it cannot be pressed into
    others = ~area_mask & (height[faces].max(axis=1) > 0.0005)
    in_view = np.all((tri_px > -1) & (tri_px < np.array(shape[::-1]) + 1), axis=2).any(axis=1)
    blocked = _fill(shape, tri_px[others & in_view]) & ~inside
    free = (~blocked).astype(np.uint8)
    outside_blocked = cv2.distanceTransform(free, cv2.DIST_L2, 5) * PIXEL_M
    inside_blocked = cv2.distanceTransform(blocked.astype(np.uint8), cv2.DIST_L2, 5) * PIXEL_M
    well_inside = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    return PlaneRaster(lo, inside, well_inside, blocked, np.where(blocked, -inside_blocked, outside_blocked))


def footprint(centre: np.ndarray, roll: np.ndarray, length: float, width: float, step: float) -> np.ndarray:
    """Points covering a length × width rectangle (roll direction along its length), every ``step``."""
    across = np.array([-roll[1], roll[0]])
    a = np.linspace(-length / 2, length / 2, max(int(math.ceil(length / step)), 1) + 1)
    b = np.linspace(-width / 2, width / 2, max(int(math.ceil(width / step)), 1) + 1)
    A, B = np.meshgrid(a, b, indexing="ij")
    return centre + A.reshape(-1, 1) * roll + B.reshape(-1, 1) * across


def _footprints(centres: np.ndarray, rolls: np.ndarray, length: float, width: float, step: float) -> np.ndarray:
    """:func:`footprint` of T tiles at once (T × points × 2), the same figures tile by tile."""
    across = np.stack([-rolls[:, 1], rolls[:, 0]], axis=1)
    a = np.linspace(-length / 2, length / 2, max(int(math.ceil(length / step)), 1) + 1)
    b = np.linspace(-width / 2, width / 2, max(int(math.ceil(width / step)), 1) + 1)
    A, B = np.meshgrid(a, b, indexing="ij")
    A, B = A.reshape(1, -1, 1), B.reshape(1, -1, 1)
    return centres[:, None, :] + A * rolls[:, None, :] + B * across[:, None, :]


TILES_AT_ONCE = 256  # candidate tiles whose footprints are looked up together (memory: ~1,500 points each)


def feasible_many(raster: "PlaneRaster", tiles: list[Tile], length: float, width: float) -> np.ndarray:
    """:func:`feasible` of every tile (T bool), looked up a batch at a time."""
    out = np.zeros(len(tiles), dtype=bool)
    if not tiles:
        return out
    centres = np.array([t.centre_uv for t in tiles], dtype=float)
    rolls = np.array([t.roll_uv for t in tiles], dtype=float)
    for a in range(0, len(tiles), TILES_AT_ONCE):
        c, r = centres[a : a + TILES_AT_ONCE], rolls[a : a + TILES_AT_ONCE]
        on = np.all(raster.lookup(raster.well_inside, _footprints(c, r, length, 0.0, PIXEL_M), False), axis=1)
        k = np.flatnonzero(on)
        if len(k):
            foot = raster.lookup(raster.to_blocked, _footprints(c[k], r[k], length, width, PIXEL_M), -1.0)
            out[a + k] = foot.min(axis=1) >= -BLOCKED_TOLERANCE_M
    return out


def _lattice(
    raster: PlaneRaster,
    direction: np.ndarray,
    length: float,
    width: float,
    pitch_along: float,
    pitch_across: float,
    rolls: tuple[np.ndarray, ...],
) -> list[Tile]:
    """Tiles in rows along ``direction`` over the area, first and last flush with its extent, no
    farther apart than the pitches; one set per roll direction given."""
    rows, cols = np.nonzero(raster.well_inside)
    uv = raster.origin + np.stack([cols, rows], axis=1) * PIXEL_M
    across = np.array([-direction[1], direction[0]])
    a, b = uv @ direction, uv @ across
    out = []
    for roll in rolls:
        along_roll = abs(float(roll @ direction)) > 0.5
        # the roll line must stay on the area; a side may overhang its open rim by the credit margin
        m = COVER_MARGIN_M
        (la, pa, ma), (lb, pb, mb) = (
            ((length, pitch_along, 0.0), (width, pitch_across, m)) if along_roll else ((width, pitch_across, m), (length, pitch_along, 0.0))
        )
        # a pixel in from the extent: a border not along the pixel grid is a pixel nearer in some rows
        ma, mb = ma - PIXEL_M if ma == 0.0 else ma, mb - PIXEL_M if mb == 0.0 else mb
        for x in _flush(a.min() - ma, a.max() + ma, la, pa):
            for y in _flush(b.min() - mb, b.max() + mb, lb, pb):
                out.append(Tile(x * direction + y * across, roll))
    return out


def _flush(lo: float, hi: float, size: float, pitch: float) -> np.ndarray:
    """Centres of ``size``-long pieces covering [lo, hi], the outer ones flush with its ends."""
    if hi - lo <= size:
        return np.array([(lo + hi) / 2])
    n = int(math.ceil((hi - lo - size) / pitch - 1e-9)) + 1
    return np.linspace(lo + size / 2, hi - size / 2, n)


def _along_borders(raster: PlaneRaster, width: float, pitch: float) -> list[Tile]:
    """Tiles with one side on a border with another feature, rolling along it, ``pitch`` apart round
    each border (the contour at half a tile's width from what is blocked)."""
    import cv2

    near = (raster.to_blocked < width / 2 + BLOCKED_TOLERANCE_M + PIXEL_M).astype(np.uint8)  # clear of it by a pixel
    contours, _ = cv2.findContours(near, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    out = []
    for contour in contours:
        px = contour[:, 0, :].astype(float)  # (x = col, y = row), in order round the border
        if len(px) < 8:
            continue
        step = np.linalg.norm(np.diff(np.vstack([px, px[:1]]), axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(step)]) * PIXEL_M
        total = s[-1]
        count = max(int(math.ceil(total / pitch - 1e-9)), 1)
        for target in np.arange(count) * total / count:
            k = int(np.searchsorted(s, target, side="right") - 1) % len(px)
            ahead, behind = px[(k + 5) % len(px)], px[(k - 5) % len(px)]
            tangent = ahead - behind
            if np.linalg.norm(tangent) < 1e-9:
                continue
            out.append(Tile(raster.origin + px[k] * PIXEL_M, tangent / np.linalg.norm(tangent)))
    return out


def _fine_along_borders(raster: PlaneRaster, width: float, step: float) -> list[Tile]:
    """As :func:`_along_borders`, at a finer spacing and both half-widths off the contour, for the gaps."""
    out = []
    for shift in (0.0, 0.5 * step):
        for t in _along_borders(raster, width, step):
            out.append(Tile(t.centre_uv + shift * t.roll_uv, t.roll_uv))
    return out


def rows_direction(raster: PlaneRaster) -> np.ndarray:
    """The long side of the area's smallest bounding rectangle: rows run along it (a plate's edges)."""
    import cv2

    rows, cols = np.nonzero(raster.inside)
    (_, _), (w, h), angle = cv2.minAreaRect(np.stack([cols, rows], axis=1).astype(np.float32))
    theta = math.radians(angle) + (0.0 if w >= h else math.pi / 2)
    return np.array([math.cos(theta), math.sin(theta)])


def cover(raster: PlaneRaster, length: float, width: float, overlap: float, border_reach: float | None = None) -> tuple[list[Tile], float]:
    """Tiles (length along the roll × width) covering the area, and the share of it they cover.

    Three rounds, each greedy over its own candidates: tiles along the borders with other features
    (kept when at least half of each is new), then a lattice of rows at the tiles' pitch (kept when
    a quarter is new), then a fine set in both directions for the gaps left. The first two give
    the regular layout a laminator would use; the last closes what a curved border leaves. What
    the three leave farther than a coverage sample's radius from what they press, and a feasible
    tile can press, then gets tiles of any roll direction (:func:`.stamp_reach.what_is_left`):
    the layouts' candidates are not every feasible tile, and a part only other tiles reach would
    otherwise be left unpressed without a word.
    """
    rows, cols = np.nonzero(raster.well_inside)  # the area's last pixel row lies within a sample's reach of its neighbour
    index = -np.ones(raster.inside.shape, dtype=np.int64)
    index[rows, cols] = np.arange(rows.size)
    credited_l, credited_w = length, width - 2 * COVER_MARGIN_M  # the face rolls to the line's ends
    pitch_l, pitch_w = length * (1.0 - overlap), width * (1.0 - overlap)
    direction = rows_direction(raster)
    across = np.array([-direction[1], direction[0]])
    rounds = [
        (_along_borders(raster, width, pitch_l), 0.3),
        (_lattice(raster, direction, length, width, pitch_l, pitch_w, (direction,)), 0.25),
        (
            _lattice(raster, direction, length, width, LATTICE_STEP_M, LATTICE_STEP_M, (direction, across))
            + _fine_along_borders(raster, width, BORDER_STEP_M),
            0.0,
        ),
    ]
    covered = np.zeros(rows.size, dtype=bool)
    chosen: list[Tile] = []
    for candidates, least_share in rounds:
        kept: list[Tile] = []
        covers: list[np.ndarray] = []
        ok = feasible_many(raster, candidates, length, width)
        usable = [t for t, good in zip(candidates, ok) if good]
        for a in range(0, len(usable), TILES_AT_ONCE):
            batch = usable[a : a + TILES_AT_ONCE]
            centres = np.array([t.centre_uv for t in batch], dtype=float)
            rolls = np.array([t.roll_uv for t in batch], dtype=float)
            looked_up = raster.lookup(index, _footprints(centres, rolls, credited_l, credited_w, PIXEL_M / 2), -1)
            for tile, credited in zip(batch, looked_up):
                credited = np.unique(credited[credited >= 0])
                if credited.size:
                    kept.append(tile)
                    covers.append(credited)
        gains = np.array([np.count_nonzero(~covered[c]) for c in covers], dtype=np.int64)
        full = max((c.size for c in covers), default=0)
        least = max(MIN_GAIN_PIXELS, int(least_share * full))
        while gains.size and gains.max() >= least:  # lazy greedy: a stale gain is recomputed before it is trusted
            k = int(np.argmax(gains))
            fresh = int(np.count_nonzero(~covered[covers[k]]))
            if fresh < gains[k]:
                gains[k] = fresh
                continue
            chosen.append(kept[k])
            covered[covers[k]] = True
            gains[k] = 0
    from .stamp_reach import what_is_left  # (it builds on this module)

    chosen += what_is_left(raster, index, covered, length, width, credited_l, credited_w, direction)
    gy, gx = np.gradient(raster.to_blocked)
    border_reach = length if border_reach is None else border_reach
    for tile in chosen:  # the direction along the nearest border, for tiles within the tool's reach of one
        ((row, col),) = raster.pixel(tile.centre_uv[None])
        if 0 <= row < gy.shape[0] and 0 <= col < gy.shape[1] and raster.to_blocked[row, col] < border_reach:
            g = np.array([gx[row, col], gy[row, col]])
            if np.linalg.norm(g) > 1e-9:
                tile.border_uv = np.array([-g[1], g[0]]) / np.linalg.norm(g)
    return chosen, float(covered.mean()) if covered.size else 0.0


def feasible(raster: PlaneRaster, tile: Tile, length: float, width: float) -> bool:
    """The roll line on the area (one pixel in: its rays must all hit it) and the footprint off every other feature."""
    line = footprint(tile.centre_uv, tile.roll_uv, length, 0.0, PIXEL_M)
    if not np.all(raster.lookup(raster.well_inside, line, False)):
        return False
    foot = footprint(tile.centre_uv, tile.roll_uv, length, width, PIXEL_M)
    return bool(raster.lookup(raster.to_blocked, foot, -1.0).min() >= -BLOCKED_TOLERANCE_M)


def patch_options(raster: PlaneRaster, p: np.ndarray, directions: list[np.ndarray], length: float, width: float) -> Iterator[Tile]:
    """The feasible tiles with the point ``p`` just inside one end of their roll line, on their
    middle or near a side, rolling along one of ``directions`` either way, in that order of
    preference: :func:`patches` takes the first, the stamp the next when that one cannot be planned."""
    inset = 0.002
    for d in [s * d for d in directions for s in (1.0, -1.0)]:
        n = np.array([-d[1], d[0]])
        for along in (length / 2 - inset, 0.0):
            for side in (0.0, width / 2 - 3 * inset, -(width / 2 - 3 * inset)):
                tile = Tile(p - d * along + n * side, d)
                if feasible(raster, tile, length, width):
                    yield tile


def patches(
    raster: PlaneRaster, missed_uv: np.ndarray, directions: list[np.ndarray], length: float, width: float, reach: float = 0.008
) -> list[Tile]:
    """Tiles for what the pressed tiles missed (the contact model's verdict, not the raster's: a
    corner, a sliver between a ring and a row): for each missed point not within ``reach`` of an
    earlier patch's middle, the first of its :func:`patch_options`."""
    out: list[Tile] = []
    missed_uv = np.asarray(missed_uv, dtype=float).reshape(-1, 2)
    near_a_patch = np.zeros(len(missed_uv), dtype=bool)
    for i, p in enumerate(missed_uv):
        if near_a_patch[i]:
            continue
        found = next(patch_options(raster, p, directions, length, width), None)
        if found is not None:
            out.append(found)
            line = footprint(found.centre_uv, found.roll_uv, length, 0.0, PIXEL_M)
            near_a_patch |= cKDTree(line).query(missed_uv, distance_upper_bound=reach)[0] < reach
    return out
