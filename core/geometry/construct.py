"""Building blocks for meshing moulds from their construction.

The example moulds are height fields over a plan domain (walls are drafted, as real moulds are)
or parametric sheets. Meshing them from plan points placed in rows along every feature line and
triangulating those points in plan keeps each crease and fillet tangent line on mesh edges: a
row whose point spacing is below 1.6 times the distance to the neighbouring rows has every
segment as a Gabriel edge, so it survives in the Delaunay triangulation and no triangle crosses it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .mesh import Mesh


@dataclass(frozen=True)
class Segment:
    """One piece of a profile in the (d, z) plane: a line, or a circular arc (``radius`` > 0).

    ``d`` is a plan coordinate across the feature (offset from a contour, or a radius), ``z`` the
    height. ``s0`` is the profile arclength at the segment start. Arcs carry their centre and
    start/end angles; ``convex`` says which way the surface bends there (seen from above).
    """

    kind: str  # "line" | "arc"
    p0: tuple[float, float]
    p1: tuple[float, float]
    s0: float
    length: float
    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.0
    a0: float = 0.0
    a1: float = 0.0

    def point(self, s: np.ndarray) -> np.ndarray:
        """(d, z) at profile arclength ``s`` (inside this segment)."""
        t = (np.asarray(s, dtype=float) - self.s0) / self.length if self.length > 0 else np.zeros_like(s)
        if self.kind == "line":
            p0, p1 = np.array(self.p0), np.array(self.p1)
            return p0 + np.outer(t, p1 - p0)
        a = self.a0 + t * (self.a1 - self.a0)
        return np.c_[self.centre[0] + self.radius * np.cos(a), self.centre[1] + self.radius * np.sin(a)]


@dataclass(frozen=True)
class Corner:
    """A profile corner as built: where it is (arclength at its middle), its fillet radius (0 if
    sharp) and its signed turn [rad] (positive = counter-clockwise in (d, z) = concave seen from +z)."""

    s: float
    radius: float
    turn: float


def filleted_profile(corners: list[tuple[float, float]], radii: list[float]) -> tuple[list[Segment], list[Corner]]:
    """A polyline in (d, z) with each interior corner rounded by a tangent arc of its radius.

    ``radii[i]`` belongs to ``corners[i + 1]``; 0 keeps the corner sharp.
    """
    pts = [np.array(c, dtype=float) for c in corners]
    if len(radii) != len(pts) - 2:
        raise ValueError("one radius per interior corner")
    segments: list[Segment] = []
    built: list[Corner] = []
    s = 0.0
    cursor = pts[0]
    for i in range(1, len(pts) - 1):
        a, b, c = pts[i - 1], pts[i], pts[i + 1]
        u = (a - b) / np.linalg.norm(a - b)
        v = (c - b) / np.linalg.norm(c - b)
        w_in, w_out = -u, v
        turn = math.atan2(w_in[0] * w_out[1] - w_in[1] * w_out[0], float(w_in @ w_out))
        r = radii[i - 1]
        half = 0.5 * (math.pi - abs(turn))
        t = r / math.tan(half) if r > 0 else 0.0
        t_in, t_out = b + u * t, b + v * t
        length = float(np.linalg.norm(t_in - cursor))
        if length > 1e-12:
            segments.append(Segment("line", tuple(cursor), tuple(t_in), s, length))
            s += length
        if r > 0:
            bis = (u + v) / np.linalg.norm(u + v)
            centre = b + bis * (r / math.sin(half))
            a0 = math.atan2(t_in[1] - centre[1], t_in[0] - centre[0])
            built.append(Corner(s + 0.5 * abs(turn) * r, r, turn))
            segments.append(Segment("arc", tuple(t_in), tuple(t_out), s, abs(turn) * r, tuple(centre), r, a0, a0 + turn))
            s += abs(turn) * r
        else:
            built.append(Corner(s, 0.0, turn))
        cursor = t_out
    length = float(np.linalg.norm(pts[-1] - cursor))
    segments.append(Segment("line", tuple(cursor), tuple(pts[-1]), s, length))
    return segments, built


def sample_profile(segments: list[Segment], spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Stations along a profile about ``spacing`` apart in 3D, with one on every segment joint.

    Returns (stations (n, 2) of (d, z), arclength s (n,)).
    """
    s_all = []
    for seg in segments:
        n = max(1, math.ceil(seg.length / spacing - 1e-9))
        if seg.kind == "arc":
            n = max(n, math.ceil(abs(seg.a1 - seg.a0) / math.radians(15.0)))
        s_all.append(seg.s0 + seg.length * np.arange(n) / n)
    end = segments[-1].s0 + segments[-1].length
    s = np.r_[np.concatenate(s_all), end]
    return profile_at(segments, s), s


def profile_at(segments: list[Segment], s: np.ndarray) -> np.ndarray:
    """(d, z) at profile arclengths ``s``."""
    s = np.asarray(s, dtype=float)
    out = np.empty((len(s), 2))
    bounds = np.array([seg.s0 for seg in segments[1:]])
    which = np.searchsorted(bounds, s, side="right")
    for i, seg in enumerate(segments):
        m = which == i
        if m.any():
            out[m] = seg.point(s[m])
    return out


def row_spacing(d: np.ndarray, spacing: float) -> np.ndarray:
    """Point spacing along each station's row: at most ``spacing`` and below 1.6 times the plan
    distance to either neighbouring row, so that every row segment is a Gabriel edge."""
    gaps = np.abs(np.diff(d))
    near = np.minimum(np.r_[np.inf, gaps], np.r_[gaps, np.inf])
    return np.minimum(spacing, 1.5 * near)


def triangulate_plan(xy: np.ndarray) -> np.ndarray:
    """Delaunay triangles of plan points (a convex domain), counter-clockwise seen from +z."""
    tri = Delaunay(xy)
    faces = tri.simplices.astype(np.int64)
    if len(np.unique(faces)) != len(xy):
        raise ValueError("plan triangulation dropped points (duplicates?)")
    a, b, c = xy[faces[:, 0]], xy[faces[:, 1]], xy[faces[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    flip = cross < 0
    faces[flip] = faces[flip][:, [0, 2, 1]]
    keep = np.abs(cross) > 1e-14
    return faces[keep]


def grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two triangles per cell of an nu × nv vertex grid (vertex index i * nv + j), alternating
    the diagonal so that the grid has no preferred direction."""
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a = i * nv + j
    b = (i + 1) * nv + j
    c = (i + 1) * nv + j + 1
    d = i * nv + j + 1
    alt = (i + j) % 2 == 0
    t1 = np.where(alt[:, None], np.c_[a, b, c], np.c_[a, b, d])
    t2 = np.where(alt[:, None], np.c_[a, c, d], np.c_[b, c, d])
    return np.r_[t1, t2].astype(np.int64)


def jittered_grid(lo: np.ndarray, hi: np.ndarray, spacing: float, rng: np.random.Generator) -> np.ndarray:
    """Plan points on a grid with a random offset of up to 30 % of the spacing: an unstructured
    triangulation like a mesher would give, aligned with nothing."""
    xs = np.arange(lo[0], hi[0] + 1e-12, spacing)
    ys = np.arange(lo[1], hi[1] + 1e-12, spacing * math.sqrt(3) / 2)
    gx, gy = np.meshgrid(xs, ys)
    gx = gx + (np.arange(len(ys))[:, None] % 2) * spacing / 2
    pts = np.c_[gx.ravel(), gy.ravel()]
    pts += rng.uniform(-0.3, 0.3, pts.shape) * spacing
    return pts


def mesh_from_height(xy: np.ndarray, z: np.ndarray, name: str) -> Mesh:
    """Lift plan points to a height field mesh with normals up (+z)."""
    # rows of neighbouring contours can meet (a contour shrunk to its medial line): one point each
    _, keep = np.unique(np.round(xy / 1e-7).astype(np.int64), axis=0, return_index=True)
    keep = np.sort(keep)
    xy, z = xy[keep], z[keep]
    faces = triangulate_plan(xy)
    return Mesh(np.c_[xy, z], faces, name=name)
