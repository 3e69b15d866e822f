"""What of a flat area the stamp can press at all, and tiles for what the cover's rounds left.

The cover's rounds (:func:`drapecell.core.contact.stamp_tiles.cover`) draw their candidates from
a few layouts: tiles along the borders at one distance from them, rows across the area, a fine
lattice. A part none of those candidates reaches need not be out of the stamp's reach. On a strip
narrower than the tile with a rising neighbour on one side and an open or falling edge on the
other (a hat's wall above a fillet the person drapes), every lattice row is centred across the
strip, so its footprint lands on the neighbour, and the border tiles' one distance from the
neighbour, read off a border the mesh draws as a staircase, puts them a pixel onto it: a fifth of
such a wall was left with no tile, and only one coarse sample of a CAD mesh showed it.

Here the reach is worked out for the tile itself, not for a layout. For each of a fan of roll
directions (:func:`fan`), the centres where a tile is feasible — its roll line on the area, its
footprint off every other feature, the rule of :func:`~drapecell.core.contact.stamp_tiles.feasible`
— are the raster eroded by the tile's shape, and what those tiles are credited with is that set
dilated by the credited footprint. A pixel outside every direction's reach cannot be pressed by a
stamp tile without landing on a neighbouring feature (:func:`reach`). What the rounds left within
reach, and farther than ``COVERAGE_RADIUS_M`` from anything they press (nearer, coverage counts it
pressed), gets tiles greedily: of every feasible tile in the fan, the one pressing most of it,
checked with the exact rule before it is taken, until none presses any (:func:`what_is_left`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import stamp_tiles as st
from .coverage import COVERAGE_RADIUS_M

TIE = 1e-6  # a point's position [pixels] this near a pixel's edge may be looked up on either side of it


@dataclass
class Fan:
    """Feasible tile centres and what they press, per roll direction, on the part of the raster
    that matters (``box``: the area's bounding box and a footprint round it)."""

    box: tuple[slice, slice]
    rolls: list[np.ndarray]  # (2,) unit roll directions
    centres: np.ndarray  # directions × h × w bool: a tile centred on the pixel, rolling that way, is feasible
    credited: list[np.ndarray]  # per direction, K × 2 (row, col) offsets from a centre of the pixels it is credited with
    reach: np.ndarray  # h × w bool: pixels of the area some feasible tile is credited with


def _offsets(roll: np.ndarray, length: float, width: float, step: float) -> np.ndarray:
    """The (row, col) pixel offsets of a footprint's points from its centre pixel (unique). A
    point halfway between two pixels (a roll along the raster's axes puts every point of a tile an
    odd number of pixels long there) is looked up in either, as the floating point of its
    position has it: both are kept, so a centre the erosion keeps is feasible by the exact rule."""
    points = st.footprint(np.zeros(2), roll, length, width, step) / st.PIXEL_M
    low, high = np.floor(points + 0.5 - TIE), np.floor(points + 0.5 + TIE)
    return np.unique(np.vstack([low, high]).astype(int)[:, ::-1], axis=0)


def _kernel(offsets: np.ndarray, dtype=np.uint8) -> np.ndarray:
    """A square kernel, anchored in its middle, with the (row, col) ``offsets`` set to 1."""
    r = int(np.abs(offsets).max()) if len(offsets) else 0
    kernel = np.zeros((2 * r + 1, 2 * r + 1), dtype=dtype)
    kernel[offsets[:, 0] + r, offsets[:, 1] + r] = 1
    return kernel


def _erode(image: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Pixels c with ``image[c + o]`` true for every offset o (outside the image: false)."""
    import cv2

    return cv2.erode(image.astype(np.uint8), _kernel(offsets), borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def _dilate(image: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Pixels p with ``image[p - o]`` true for some offset o."""
    import cv2

    return cv2.dilate(image.astype(np.uint8), _kernel(-offsets), borderType=cv2.BORDER_CONSTANT, borderValue=0).astype(bool)


def _sums(image: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Per pixel c, how many of ``image[c + o]`` are true (outside the image: none)."""
    import cv2

    kernel = _kernel(offsets, np.float32)
    sums = cv2.filter2D(image.astype(np.float32), -1, kernel, borderType=cv2.BORDER_CONSTANT)
    return np.rint(sums)  # (a large kernel's sums come by DFT, a little off whole numbers)


def fan(
    raster: st.PlaneRaster,
    length: float,
    width: float,
    credited_length: float,
    credited_width: float,
    first: np.ndarray,
    around: np.ndarray | None = None,
) -> Fan:
    """Each roll direction's feasible centres and what they press, from ``first`` (the rows'
    direction) on, so many that between neighbouring ones a footprint's corner moves at most a
    pixel: the reach misses no tile by more than a pixel's turn. Worked out where tiles pressing
    the pixels ``around`` (H × W bool; default: the whole area) can lie and what they land on."""
    around = raster.well_inside if around is None else around
    rows, cols = np.nonzero(around)
    h, w = raster.well_inside.shape
    half_diagonal = math.hypot(length, width) / 2
    pad = 2 * int(math.ceil(half_diagonal / st.PIXEL_M)) + 2
    if rows.size:
        box = (slice(max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)), slice(max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)))
    else:
        box = (slice(0, 0), slice(0, 0))
    inside = raster.well_inside[box]
    free = raster.to_blocked[box] >= -st.BLOCKED_TOLERANCE_M
    count = int(math.ceil(math.pi * half_diagonal / st.PIXEL_M))
    base = math.atan2(float(first[1]), float(first[0]))
    rolls, centres, credited = [], [], []
    reached = np.zeros_like(inside)
    for k in range(count):
        angle = base + k * math.pi / count
        roll = np.array([math.cos(angle), math.sin(angle)])
        feasible = _erode(inside, _offsets(roll, length, 0.0, st.PIXEL_M)) & _erode(free, _offsets(roll, length, width, st.PIXEL_M))
        pressed = _offsets(roll, credited_length, credited_width, st.PIXEL_M / 2)
        reached |= _dilate(feasible, pressed)
        rolls.append(roll)
        centres.append(feasible)
        credited.append(pressed)
    return Fan(box, rolls, np.array(centres).reshape(count, *inside.shape), credited, reached & inside)


def reach(raster: st.PlaneRaster, length: float, width: float, first: np.ndarray | None = None) -> np.ndarray:
    """The area's pixels (H × W bool) some feasible tile is credited with: outside them the stamp
    cannot press the area without its footprint landing on a neighbouring feature."""
    first = st.rows_direction(raster) if first is None else first
    found = fan(raster, length, width, length, width - 2 * st.COVER_MARGIN_M, first)
    out = np.zeros_like(raster.well_inside)
    out[found.box] = found.reach
    return out


def _around(row: int, col: int, r: int, shape: tuple[int, ...]) -> tuple[slice, slice]:
    """The pixels within ``r`` of (row, col), as far as the image goes."""
    return slice(max(row - r, 0), min(row + r + 1, shape[0])), slice(max(col - r, 0), min(col + r + 1, shape[1]))


def _near(pressed: np.ndarray) -> np.ndarray:
    """Pixels within COVERAGE_RADIUS_M of a pressed one: coverage counts a sample there pressed."""
    r = int(COVERAGE_RADIUS_M / st.PIXEL_M + TIE)
    square = [(a, b) for a in range(-r, r + 1) for b in range(-r, r + 1)]
    disk = np.array([ab for ab in square if math.hypot(*ab) * st.PIXEL_M <= COVERAGE_RADIUS_M + 1e-9])
    return _dilate(pressed, disk)


def what_is_left(
    raster: st.PlaneRaster,
    index: np.ndarray,
    covered: np.ndarray,
    length: float,
    width: float,
    credited_length: float,
    credited_width: float,
    first: np.ndarray,
) -> list[st.Tile]:
    """Tiles for what the cover's rounds left within the stamp's reach, farther than
    COVERAGE_RADIUS_M from what they press (``covered``, one flag per pixel of ``index``, is
    updated): greedily, the feasible tile of the fan that presses most of it, until none does."""
    pressed = np.zeros(index.shape, dtype=bool)
    on = index >= 0
    pressed[on] = covered[index[on]]
    far = raster.well_inside & ~_near(pressed)
    if not far.any():
        return []
    found = fan(raster, length, width, credited_length, credited_width, first, around=far)
    box = found.box
    sub_index = index[box]
    todo = found.reach & far[box]
    gains = np.array([_sums(todo, k) * c for k, c in zip(found.credited, found.centres)])
    reach_px = max(int(np.abs(k).max()) for k in found.credited) + 2  # a tile's credited pixels lie this near its centre
    origin = raster.origin + np.array([box[1].start, box[0].start]) * st.PIXEL_M
    px_rows, px_cols = np.nonzero(on)  # pixel of each flag of ``covered`` (``index`` numbers them in this order)
    rejected = np.zeros(gains.shape, dtype=bool)
    chosen: list[st.Tile] = []
    while gains.size and gains.max() >= 1.0:
        k, row, col = np.unravel_index(int(np.argmax(gains)), gains.shape)
        tile = st.Tile(origin + np.array([col, row]) * st.PIXEL_M, found.rolls[k])
        pixels = raster.lookup(index, st.footprint(tile.centre_uv, tile.roll_uv, credited_length, credited_width, st.PIXEL_M / 2), -1)
        pixels = np.unique(pixels[pixels >= 0])
        fresh = pixels[~covered[pixels]]
        useful = todo[px_rows[fresh] - box[0].start, px_cols[fresh] - box[1].start].any() if fresh.size else False
        if not useful or not st.feasible(raster, tile, length, width):  # the erosion's pixel rounding let it through
            rejected[k, row, col] = True
            gains[k, row, col] = 0.0
            continue
        chosen.append(tile)
        covered[pixels] = True
        # what it presses, and what lies within COVERAGE_RADIUS_M of that, is done: the gains of the
        # tiles whose credited pixels reach there are worked out again
        window, source = _around(row, col, 2 * reach_px, todo.shape), _around(row, col, 3 * reach_px, todo.shape)
        local = sub_index[window]
        block = np.zeros(local.shape, dtype=bool)
        block[local >= 0] = covered[local[local >= 0]]
        todo[window] &= ~_near(block)
        inner = tuple(slice(a.start - b.start, a.stop - b.start) for a, b in zip(window, source))
        for j, offsets in enumerate(found.credited):
            gains[j][window] = _sums(todo[source], offsets)[inner] * (found.centres[j][window] & ~rejected[j][window])
    return chosen
