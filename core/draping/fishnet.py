"""Kinematic ("fishnet") draping: the fibre net of a woven ply laid on the mould.

Fibres are inextensible and crossovers turn freely, so the fabric deforms by shear only (a
Chebyshev net). From a start point two generator fibres are laid along discrete geodesics at
the fibre angles; every other node is where two spheres of radius d around its two known
neighbours meet the surface (Newton in the local tangent plane, nodes of one anti-diagonal of
all four quadrants at once). The shear of a cell is the deviation of its corner angle from 90°.
This gives r_mold(u, v) for any ply point: its fibre coordinates locate a net cell, and the
cell's corners interpolate the point on the mould.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from .surface import MeshSurface

NEWTON_ITERATIONS = 6
CHORD_ITERATIONS = 3


@dataclass
class FibreNet:
    """Net nodes (I, J, 3) on the mould, node (i, j) at index (i - i0, j - j0); ``d`` the cell size.

    Node (i, j) is the ply point q0 + d·(i·f1 + j·f2), f1 = (cos θ, sin θ) the warp direction and
    f2 = (−sin θ, cos θ) the weft direction in the ply plane.
    """

    nodes: np.ndarray
    normals: np.ndarray
    i0: int
    j0: int
    d: float
    fibre_angle_rad: float
    q0: np.ndarray  # start point in the ply plane (u, v) [m]
    extended: np.ndarray  # (I, J) bool: node lies on the rim extension, not the mould
    residual_m: float  # worst |chord − d| over all net edges

    @property
    def shape(self) -> tuple[int, int]:
        return self.nodes.shape[:2]

    def cell_shear(self) -> np.ndarray:
        """(I−1, J−1) shear angle of each cell [rad]: 90° minus the angle between its mean warp and weft edges."""
        p = self.nodes
        eu = 0.5 * ((p[1:, :-1] - p[:-1, :-1]) + (p[1:, 1:] - p[:-1, 1:]))
        ev = 0.5 * ((p[:-1, 1:] - p[:-1, :-1]) + (p[1:, 1:] - p[1:, :-1]))
        cos = np.einsum("ijk,ijk->ij", eu, ev) / (np.linalg.norm(eu, axis=2) * np.linalg.norm(ev, axis=2))
        return math.pi / 2 - np.arccos(np.clip(cos, -1.0, 1.0))

    def fibre_coords(self, uv: np.ndarray) -> np.ndarray:
        """(P, 2) continuous net indices (i, j) of ply points (u, v) [m]."""
        c, s = math.cos(self.fibre_angle_rad), math.sin(self.fibre_angle_rad)
        w = np.asarray(uv, dtype=float) - self.q0
        return np.c_[w @ np.array([c, s]), w @ np.array([-s, c])] / self.d

    def _cell(self, uv: np.ndarray):
        a = self.fibre_coords(uv)
        gi, gj = a[:, 0] + self.i0, a[:, 1] + self.j0
        ni, nj = self.shape
        outside = (gi < -1e-9) | (gj < -1e-9) | (gi > ni - 1 + 1e-9) | (gj > nj - 1 + 1e-9)
        if outside.any():
            k = int(np.flatnonzero(outside)[0])
            raise PlanningError(f"fishnet: ply point {np.round(np.asarray(uv)[k], 4).tolist()} m lies outside the computed net")
        i = np.clip(np.floor(gi).astype(int), 0, ni - 2)
        j = np.clip(np.floor(gj).astype(int), 0, nj - 2)
        return i, j, gi - i, gj - j

    def map(self, uv: np.ndarray, surface: MeshSurface | None = None) -> np.ndarray:
        """r_mold(u, v): the mould points (P, 3) of ply points (P, 2), bilinear in their net cell
        and projected back onto the surface when it is given."""
        i, j, a, b = self._cell(np.atleast_2d(uv))
        p = self.nodes
        out = (
            ((1 - a) * (1 - b))[:, None] * p[i, j]
            + (a * (1 - b))[:, None] * p[i + 1, j]
            + ((1 - a) * b)[:, None] * p[i, j + 1]
            + (a * b)[:, None] * p[i + 1, j + 1]
        )
        return surface.project(out).points if surface is not None else out

    def fibre_directions(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Unit warp and weft tangents (P, 3) at ply points: the mean edge directions of their cell."""
        i, j, _, _ = self._cell(np.atleast_2d(uv))
        p = self.nodes
        warp = 0.5 * ((p[i + 1, j] - p[i, j]) + (p[i + 1, j + 1] - p[i, j + 1]))
        weft = 0.5 * ((p[i, j + 1] - p[i, j]) + (p[i + 1, j + 1] - p[i + 1, j]))
        return _unit(warp), _unit(weft)

    def shear_at(self, uv: np.ndarray) -> np.ndarray:
        i, j, _, _ = self._cell(np.atleast_2d(uv))
        return self.cell_shear()[i, j]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _tangent_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    helper = np.where(np.abs(n[:, [0]]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = _unit(np.cross(n, helper))
    return e1, np.cross(n, e1)


def _rotate_in_plane(t: np.ndarray, n: np.ndarray, angle: float) -> np.ndarray:
    return math.cos(angle) * t + math.sin(angle) * np.cross(n, t)


def _geodesics(surface: MeshSurface, start: np.ndarray, directions: np.ndarray, d: float, steps: int) -> np.ndarray:
    """(W, steps + 1, 3): W discrete geodesics from ``start`` along unit tangent ``directions``,
    with chords of exactly d (each next point keeps the previous chord's direction, made
    tangent at the current point: the straightest continuation)."""
    w = len(directions)
    out = np.empty((w, steps + 1, 3))
    out[:, 0] = start
    direction = directions.copy()
    current = np.repeat(start[None], w, axis=0)
    for k in range(1, steps + 1):
        proj = surface.project(current + d * direction)
        nxt = proj.points
        for _ in range(CHORD_ITERATIONS):
            nxt = surface.project(current + d * _unit(nxt - current)).points
        out[:, k] = nxt
        n = surface.project(nxt).normals
        chord = nxt - current
        direction = _unit(chord - np.einsum("ij,ij->i", chord, n)[:, None] * n)
        current = nxt
    return out


def drape(
    surface: MeshSurface,
    start: np.ndarray,
    reference: np.ndarray,
    fibre_angle_rad: float,
    d: float,
    i_range: tuple[int, int],
    j_range: tuple[int, int],
    q0: np.ndarray = np.zeros(2),
    wanted: np.ndarray | None = None,
) -> FibreNet:
    """Lay a fibre net of cell size ``d`` [m] with warp at ``fibre_angle_rad`` from ``reference``
    (a direction at ``start``, made tangent there), nodes i in [i_range], j in [j_range] (both
    ranges include 0: the start point). With ``wanted`` (I, J bool), only those nodes and the
    ones they depend on are placed (the others stay NaN)."""
    (imin, imax), (jmin, jmax) = i_range, j_range
    if not (imin <= 0 <= imax and jmin <= 0 <= jmax) or d <= 0:
        raise PlanningError(f"fishnet: index ranges {i_range}, {j_range} must contain 0 and d > 0")
    first = surface.project(np.asarray(start, dtype=float)[None])
    s0, n0 = first.points[0], first.normals[0]
    ref = np.asarray(reference, dtype=float)
    ref = ref - ref.dot(n0) * n0
    if np.linalg.norm(ref) < 1e-9:
        raise PlanningError("fishnet: the reference direction is normal to the mould at the start point")
    ref = ref / np.linalg.norm(ref)
    warp = _rotate_in_plane(ref, n0, fibre_angle_rad)
    weft = _rotate_in_plane(ref, n0, fibre_angle_rad + math.pi / 2)
    ni, nj = imax - imin + 1, jmax - jmin + 1
    nodes = np.full((ni, nj, 3), np.nan)
    i0, j0 = -imin, -jmin
    steps = max(imax, -imin, jmax, -jmin)
    arms = _geodesics(surface, s0, np.array([warp, -warp, weft, -weft]), d, steps)
    nodes[i0, j0] = s0
    nodes[i0 + 1 :, j0] = arms[0, 1 : imax + 1]
    nodes[:i0, j0] = arms[1, 1 : -imin + 1][::-1]
    nodes[i0, j0 + 1 :] = arms[2, 1 : jmax + 1]
    nodes[i0, :j0] = arms[3, 1 : -jmin + 1][::-1]
    # every node off the generators, anti-diagonal by anti-diagonal over all four quadrants
    ii, jj = np.meshgrid(np.arange(imin, imax + 1), np.arange(jmin, jmax + 1), indexing="ij")
    ring = np.abs(ii) + np.abs(jj)
    inner = (ii != 0) & (jj != 0)
    if wanted is not None:
        inner &= _dependencies(np.asarray(wanted, dtype=bool), i0, j0)
    for k in range(2, int(ring.max()) + 1):
        sel = inner & (ring == k)
        if not sel.any():
            continue
        i, j = ii[sel], jj[sel]
        si, sj = np.sign(i), np.sign(j)
        a = nodes[i - si + i0, j + j0]
        b = nodes[i + i0, j - sj + j0]
        c = nodes[i - si + i0, j - sj + j0]
        nodes[i + i0, j + j0] = _sphere_meet(surface, a, b, c, d)
    placed = np.isfinite(nodes[..., 0])
    normals = np.full_like(nodes, np.nan)
    extended = np.zeros((ni, nj), dtype=bool)
    final = surface.project(nodes[placed])
    nodes[placed], normals[placed], extended[placed] = final.points, final.normals, final.extended
    with np.errstate(invalid="ignore"):
        residual = max(
            float(np.nanmax(np.abs(np.linalg.norm(np.diff(nodes, axis=0), axis=2) - d))),
            float(np.nanmax(np.abs(np.linalg.norm(np.diff(nodes, axis=1), axis=2) - d))),
        )
    return FibreNet(nodes, normals, i0, j0, d, fibre_angle_rad, np.asarray(q0, dtype=float), extended, residual)


def _dependencies(wanted: np.ndarray, i0: int, j0: int) -> np.ndarray:
    """Nodes that wanted nodes depend on: in each quadrant, every node between a wanted one and
    the generators (a reversed cumulative 'or' outward from the start)."""
    need = np.zeros_like(wanted)
    for rows in (slice(i0, None), slice(i0, None, -1) if i0 > 0 else slice(0, 1)):
        for cols in (slice(j0, None), slice(j0, None, -1) if j0 > 0 else slice(0, 1)):
            block = wanted[rows, cols]
            acc = np.flip(np.logical_or.accumulate(np.flip(block, 0), 0), 0)
            acc = np.flip(np.logical_or.accumulate(np.flip(acc, 1), 1), 1)
            need[rows, cols] |= acc
    return need


def _sphere_meet(surface: MeshSurface, a: np.ndarray, b: np.ndarray, c: np.ndarray, d: float) -> np.ndarray:
    """Points on the surface at distance d from both a and b, on the far side from c (the
    parallelogram guess a + b − c, then Newton in the tangent plane)."""
    p = surface.project(a + b - c).points
    for _ in range(NEWTON_ITERATIONS):
        proj = surface.project(p)
        p, n = proj.points, proj.normals
        e1, e2 = _tangent_basis(n)
        ra, rb = p - a, p - b
        f = np.c_[np.einsum("ij,ij->i", ra, ra) - d * d, np.einsum("ij,ij->i", rb, rb) - d * d]
        J = 2.0 * np.stack(
            [
                np.c_[np.einsum("ij,ij->i", ra, e1), np.einsum("ij,ij->i", ra, e2)],
                np.c_[np.einsum("ij,ij->i", rb, e1), np.einsum("ij,ij->i", rb, e2)],
            ],
            axis=1,
        )
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        da = -(J[:, 1, 1] * f[:, 0] - J[:, 0, 1] * f[:, 1]) / det
        db = -(-J[:, 1, 0] * f[:, 0] + J[:, 0, 0] * f[:, 1]) / det
        step = np.c_[da, db]
        step *= np.minimum(1.0, 0.5 * d / np.maximum(np.linalg.norm(step, axis=1), 1e-300))[:, None]
        p = p + step[:, [0]] * e1 + step[:, [1]] * e2
    return surface.project(p).points


def net_for_outline(
    surface: MeshSurface, outline_uv: np.ndarray, q0: np.ndarray, start: np.ndarray, reference: np.ndarray, fibre_angle_rad: float, d: float
) -> FibreNet:
    """The net that covers a ply outline (polygon, ply plane [m]) laid from ply point ``q0`` at mould point ``start``."""
    c, s = math.cos(fibre_angle_rad), math.sin(fibre_angle_rad)
    w = np.asarray(outline_uv, dtype=float) - q0
    a = np.c_[w @ np.array([c, s]), w @ np.array([-s, c])] / d
    i_range = (min(0, math.floor(a[:, 0].min()) - 1), max(0, math.ceil(a[:, 0].max()) + 1))
    j_range = (min(0, math.floor(a[:, 1].min()) - 1), max(0, math.ceil(a[:, 1].max()) + 1))
    ii, jj = np.meshgrid(np.arange(i_range[0], i_range[1] + 1), np.arange(j_range[0], j_range[1] + 1), indexing="ij")
    # a node is wanted when a cell it belongs to reaches into the ply (its cell centre or any corner inside, with a margin)
    flat = q0 + d * (ii[..., None] * np.array([c, s]) + jj[..., None] * np.array([-s, c]))
    wanted = inside_polygon(flat.reshape(-1, 2), np.asarray(outline_uv, dtype=float), margin=1.5 * d).reshape(ii.shape)
    return drape(surface, start, reference, fibre_angle_rad, d, i_range, j_range, q0, wanted)


def inside_polygon(points: np.ndarray, polygon: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """Points inside ``polygon`` or within ``margin`` of its edges (even-odd rule) [m]."""
    x, y = points[:, 0:1], points[:, 1:2]
    a, b = polygon, np.roll(polygon, -1, axis=0)
    crosses = ((a[:, 1] > y) != (b[:, 1] > y)) & (x < (b[:, 0] - a[:, 0]) * (y - a[:, 1]) / (b[:, 1] - a[:, 1] + 1e-300) + a[:, 0])
    inside = crosses.sum(axis=1) % 2 == 1
    if margin > 0:
        ab = b - a
        t = np.clip(((points[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1), 0, 1)
        dist = np.linalg.norm(points[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
        inside |= dist <= margin
    return inside
