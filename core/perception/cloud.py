"""RGB-D frame → fixed-size coloured point cloud, the paper's preprocessing (section 3.3).

align colour to depth → deproject to N × 6 (XYZ [m] world, RGB 0..1) → drop non-finite and
duplicate points → crop to the mould's axis-aligned box → farthest-point-sample to M points.

What makes it fit the camera's 33 ms on one core, each step computing what the plain version did:

* the crop is decided before anything is deprojected: the box's corners projected into the
  depth image bound a pixel rectangle, and their camera depths bound the depth range, so only
  pixels that can lie in the box are deprojected and tested (the exact per-point box test still
  decides; the rectangle only skips pixels that cannot pass it);
* duplicates: two different depth pixels can only share a ``resolution_m`` cell when they are
  closer to the camera than a bound that follows from the focal length (``_pixels_can_collide``);
  the quantised-coordinate ``unique_points`` runs only when the frame comes that close;
* points are kept as 3 × N rows (contiguous per coordinate) for the transform and the box test;
* FPS is exact and in numpy, but its per-sample work is confined to a small candidate set and to
  the points a new sample can change (``farthest_point_sample``); it returns the same indices,
  in the same order, as the plain O(N·M) loop (``_fps_loop``, kept as the reference).

The clouds and samples are bit for bit those of the plain pipeline (tests/perception/test_cloud.py
holds the plain versions). bench/bench_perception.py measured about 6 ms for the cloud and 14 ms
for the sample at M = 2048 (10 ms at 512) of CPU per 848 × 480 tray frame.

FPS runs on a voxel-thinned cloud (one point per ``voxel_m`` cell, the cell's first point), as
the dataset always has: FPS picks points about the sampling spacing apart anyway. Its cost is a
coarser cover: on the tray at M = 2048 the farthest cloud point is 15.8 mm from the sample, 12.6 mm
with exact FPS of the whole cloud (``voxel_m=None``, about 3× the time); 28.6 vs 26.3 mm at 512.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .align import colors_at
from .camera_model import Intrinsics


@dataclass(frozen=True)
class Box:
    """An axis-aligned box [m] in world."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    @classmethod
    def around(cls, vertices: np.ndarray, margin_m: float = 0.03, above_m: float = 0.30) -> "Box":
        """The mould's box with a margin, extended upwards so the tool over it is kept."""
        lo, hi = vertices.min(axis=0) - margin_m, vertices.max(axis=0) + margin_m
        hi[2] += above_m - margin_m
        return cls(tuple(lo.tolist()), tuple(hi.tolist()))

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Whether each point of ``p`` (… × 3) is inside (float32 bounds; axis by axis, which is
        several times faster than a broadcast test and an ``all`` over the last axis)."""
        lo, hi = np.asarray(self.lo, np.float32), np.asarray(self.hi, np.float32)
        inside = p[..., 0] >= lo[0]
        for i in range(3):
            c = p[..., i]
            if i:
                inside &= c >= lo[i]
            inside &= c <= hi[i]
        return inside

    def contains_rows(self, p: np.ndarray) -> np.ndarray:
        """``contains`` for 3 × N points (contiguous rows: the fast layout)."""
        lo, hi = np.asarray(self.lo, np.float32), np.asarray(self.hi, np.float32)
        inside = p[0] >= lo[0]
        for i in range(3):
            if i:
                inside &= p[i] >= lo[i]
            inside &= p[i] <= hi[i]
        return inside

    def corners(self) -> np.ndarray:
        """8 × 3 corners [m]: the box is their convex hull, which is what the pixel bound needs."""
        lo, hi = np.asarray(self.lo, float), np.asarray(self.hi, float)
        sel = np.array([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)], dtype=bool)
        return np.where(sel, hi, lo)


@dataclass(frozen=True)
class PixelWindow:
    """Depth pixels that can deproject into a box: rows [v0, v1), columns [u0, u1), and depth
    values [units] in [d_lo, d_hi]. A superset: the per-point box test still decides."""

    v0: int
    v1: int
    u0: int
    u1: int
    d_lo: float
    d_hi: float


def box_pixel_window(box: Box, intr: Intrinsics, T_world_camera: np.ndarray, depth_scale: float) -> PixelWindow:
    """The pixel rectangle and depth range that can hold points of ``box``.

    A box in front of the camera projects into the convex hull of its projected corners, and a
    point deprojected from pixel (u, v) projects back to (u, v), so only pixels inside the
    corners' bounding rectangle can give points in the box; camera z is linear, so its range
    over the box is its range over the corners. One pixel and one depth unit of margin cover
    rounding. A box reaching behind the camera keeps the whole image.
    """
    T = np.asarray(T_world_camera, dtype=float)
    cam = (box.corners() - T[:3, 3]) @ T[:3, :3]  # world → camera (R^T (p − t))
    z = cam[:, 2]
    d_lo, d_hi = z.min() / depth_scale - 1.0, max(z.max(), 0.0) / depth_scale + 1.0
    if z.min() <= 1e-6:
        return PixelWindow(0, intr.height, 0, intr.width, 0.0, d_hi)
    u = cam[:, 0] / z * intr.fx + intr.cx
    v = cam[:, 1] / z * intr.fy + intr.cy
    u0, u1 = max(0, int(np.floor(u.min())) - 1), min(intr.width, int(np.ceil(u.max())) + 2)
    v0, v1 = max(0, int(np.floor(v.min())) - 1), min(intr.height, int(np.ceil(v.max())) + 2)
    return PixelWindow(v0, max(v0, v1), u0, max(u0, u1), float(d_lo), float(d_hi))


def rgbd_to_cloud(
    depth: np.ndarray,
    color: np.ndarray,
    depth_intr: Intrinsics,
    color_intr: Intrinsics | None,
    T_depth_color: np.ndarray | None,
    T_world_camera: np.ndarray,
    depth_scale: float,
    box: Box | None = None,
    extra: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """N × 6 float32 cloud (world XYZ, RGB 0..1) of the valid, unique depth pixels inside ``box``.

    ``color`` is the colour camera's image (aligned here) or, when ``color_intr`` is None,
    already aligned to depth. ``extra`` (H × W, e.g. the simulator's labels) is carried along.
    Depth 0 (or, in a float image, anything not positive) is no return. Points come in row-major
    pixel order.
    """
    if box is None:
        win = PixelWindow(0, depth.shape[0], 0, depth.shape[1], 0.0, np.inf)
    else:
        win = box_pixel_window(box, depth_intr, T_world_camera, depth_scale)
    sub = depth[win.v0 : win.v1, win.u0 : win.u1]
    if np.issubdtype(sub.dtype, np.integer):  # compare in the image's own integer type (fast)
        info = np.iinfo(sub.dtype)
        d_lo = max(1, int(np.floor(win.d_lo)))
        d_hi = int(min(info.max, np.ceil(win.d_hi)))
        mask = (sub >= d_lo) & (sub <= d_hi)
    else:
        mask = (sub > 0) & (sub >= win.d_lo) & (sub <= win.d_hi)
    v, u = np.nonzero(mask)
    z = sub[mask].astype(np.float32) * np.float32(depth_scale)  # row-major, as nonzero lists them
    v += win.v0
    u += win.u0
    cam = _deproject_rows(u, v, z, depth_intr)
    T = np.asarray(T_world_camera, dtype=np.float32)
    xyz = T[:3, :3] @ cam + T[:3, 3:4]  # 3 × N world rows
    keep = box.contains_rows(xyz) if box is not None else np.ones(xyz.shape[1], dtype=bool)
    if not (np.issubdtype(depth.dtype, np.integer) and np.isfinite(T).all()):  # else finite by construction
        keep &= np.isfinite(xyz).all(axis=0)
    v, u, z = v[keep], u[keep], z[keep]
    cloud = np.empty((len(z), 6), dtype=np.float32)
    cloud[:, :3] = np.compress(keep, xyz, axis=1).T
    if color_intr is None:
        rgb = color[v, u]
    else:
        rgb = colors_at(np.compress(keep, cam, axis=1), color, color_intr, T_depth_color)
    np.divide(rgb, np.float32(255.0), out=cloud[:, 3:], dtype=np.float32)
    if len(z) and _pixels_can_collide(depth_intr, float(z.min()), UNIQUE_RESOLUTION_M):
        cloud, first = unique_points(cloud, UNIQUE_RESOLUTION_M)
    else:
        first = slice(None)
    carried = None if extra is None else np.take(extra.reshape(-1), v * extra.shape[1] + u)[first]
    return cloud, carried


def _deproject_rows(u: np.ndarray, v: np.ndarray, z: np.ndarray, intr: Intrinsics) -> np.ndarray:
    """3 × N camera-frame points [m] of pixels (u, v) at depth z (float32)."""
    return np.stack(
        [
            (u.astype(np.float32) - np.float32(intr.cx)) * (z / np.float32(intr.fx)),
            (v.astype(np.float32) - np.float32(intr.cy)) * (z / np.float32(intr.fy)),
            z,
        ]
    )


UNIQUE_RESOLUTION_M = 1e-4  # points closer than this (per axis cell) count as duplicates


def _pixels_can_collide(intr: Intrinsics, z_min_m: float, resolution_m: float) -> bool:
    """Whether two different depth pixels, both at depth ≥ ``z_min_m``, can fall into one
    ``resolution_m`` cell.

    Points in one cell are within δ = √3·resolution. A pixel's point projects back to its pixel,
    so two points from different pixels differ by ≥ 1 px in u or v; and for points δ apart at
    depth ≥ z, |Δu| ≤ fx·δ·(1 + max|u − cx|/fx)/z (likewise v). So they cannot share a cell when
    z > δ·max(fx + max|u − cx|, fy + max|v − cy|); a factor 2 covers float rounding. For the
    D455 at 0.1 mm that is about 0.3 m, under its 0.4 m minimum range.
    """
    delta = np.sqrt(3.0) * resolution_m
    reach_u = intr.fx + max(abs(intr.cx), abs(intr.width - 1 - intr.cx))
    reach_v = intr.fy + max(abs(intr.cy), abs(intr.height - 1 - intr.cy))
    return z_min_m <= 2.0 * delta * max(reach_u, reach_v)


def unique_points(cloud: np.ndarray, resolution_m: float = UNIQUE_RESOLUTION_M) -> tuple[np.ndarray, np.ndarray]:
    """Drop points whose XYZ repeats at ``resolution_m`` (keeps the first); returns (cloud, kept index)."""
    if len(cloud) == 0:
        return cloud, np.zeros(0, dtype=np.int64)
    first = _first_per_cell(cloud[:, :3], resolution_m)
    return cloud[first], first


def _first_per_cell(xyz: np.ndarray, cell_m: float) -> np.ndarray:
    """Sorted index of the first point in each occupied ``cell_m`` cube."""
    q = np.floor(np.ascontiguousarray(xyz.T) / np.float32(cell_m)).astype(np.int64)
    q -= q.min(axis=1, keepdims=True)
    dims = q.max(axis=1) + 1
    if float(np.prod(dims.astype(float))) >= 2.0**62:  # too wide a cloud to number its cells
        return np.sort(np.unique(q.T, axis=0, return_index=True)[1])
    key = (q[1] * dims[0] + q[0]) * dims[2] + q[2]  # y, x, z: nearly sorted in pixel order (faster sort)
    order = np.argsort(key, kind="stable")
    ks = key[order]
    new = np.empty(len(ks), dtype=bool)
    new[0] = True
    np.not_equal(ks[1:], ks[:-1], out=new[1:])
    first = order[new]
    first.sort()
    return first


def voxel_thin(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Index of one point per occupied voxel (the first in each), in ascending order."""
    if len(xyz) == 0:
        return np.zeros(0, dtype=np.int64)
    return _first_per_cell(xyz, voxel_m)


def _sq_dist(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, sx: np.ndarray | np.floating, sy: np.ndarray | np.floating, sz: np.ndarray | np.floating
) -> np.ndarray:
    """Squared distances in float32, always rounded as (dx² + dy²) + dz², so that every path of the
    FPS (and a brute-force ``((p − s)**2).sum(-1)``) compares identical numbers."""
    d = x - sx
    d *= d
    t = y - sy
    t *= t
    d += t
    t = z - sz
    t *= t
    d += t
    return d


def _fps_loop(xyz: np.ndarray, m: int, start: int = 0) -> np.ndarray:
    """Plain FPS (O(N·m), float32 in place): the reference the fast path must equal; n > m."""
    p = np.ascontiguousarray(xyz, dtype=np.float32)
    x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    best = np.full(len(p), np.inf, dtype=np.float32)
    out = np.empty(m, dtype=np.int64)
    i = start
    for k in range(m):
        out[k] = i
        np.minimum(best, _sq_dist(x, y, z, x[i], y[i], z[i]), out=best)
        i = int(best.argmax())
    return out


def _concat_ranges(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The aranges [a_i, b_i) end to end, and their lengths (vectorised)."""
    n = b - a
    total = int(n.sum())
    if total == 0:
        return np.zeros(0, dtype=np.int64), n
    return np.repeat(a - (np.cumsum(n) - n), n) + np.arange(total), n


PLAIN_FIRST = 64
CELL_FACTOR = 0.5  # grid cell side over the sample spacing: smaller cells gather fewer far points (measured)


def farthest_point_sample(xyz: np.ndarray, m: int, start: int = 0, candidates: int = 128) -> np.ndarray:
    """Indices of ``m`` points by exact farthest-point sampling, starting at ``start``.

    The same indices in the same order as the plain loop (``_fps_loop``; ties go to the lowest
    index), at a fraction of its cost, because each sample is chosen and applied where it matters:

    * phase: the ``candidates`` points farthest from the samples so far, C, and τ the largest
      distance outside C. Distances only shrink, so while some point of C is farther than τ the
      next sample is in C: FPS runs inside C on a precomputed C × C distance table until C's
      maximum drops to τ (tens of samples a phase);
    * then the phase's samples update the rest of the cloud, but only the points in x-y grid cells
      within the phase's largest distance of a sample: no point farther can get nearer.

    With fewer than ``m`` points, every point is taken and the rest repeats from the start, so
    the output always has ``m`` rows.
    """
    n = len(xyz)
    if n == 0:
        raise ValueError("farthest_point_sample: empty cloud")
    if n <= m:
        return np.resize(np.arange(n), m)
    if n <= 2 * candidates or m <= 8:
        return _fps_loop(xyz, m, start)
    p = np.ascontiguousarray(xyz, dtype=np.float32)
    x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    # an x-y grid of about four cells per sample; points listed cell by cell (row-major)
    lo = p[:, :2].min(axis=0).astype(np.float64)
    ext = p[:, :2].max(axis=0).astype(np.float64) - lo
    h = max(CELL_FACTOR * float(np.sqrt(max(ext[0] * ext[1], 1e-12) / m)), float(ext.max()) / 2048.0, 1e-9)
    nx, ny = int(ext[0] // h) + 1, int(ext[1] // h) + 1
    cx = np.minimum(((x - lo[0]) / h).astype(np.int64), nx - 1)
    cy = np.minimum(((y - lo[1]) / h).astype(np.int64), ny - 1)
    cell = cy * nx + cx
    by_cell = np.argsort(cell, kind="stable")
    cell_start = np.searchsorted(cell[by_cell], np.arange(nx * ny + 1))

    best = _sq_dist(x, y, z, x[start], y[start], z[start])
    out = np.empty(m, dtype=np.int64)
    out[0] = start
    k = 1
    while k < min(m, PLAIN_FIRST):  # the first samples each change much of the cloud: plain steps
        j = int(best.argmax())
        out[k] = j
        k += 1
        np.minimum(best, _sq_dist(x, y, z, x[j], y[j], z[j]), out=best)
    while k < m:
        part = np.argpartition(best, n - candidates - 1)
        C = np.sort(part[n - candidates :])  # ascending index: argmax breaks ties as the loop does
        tau = best[part[n - candidates - 1]]
        v = best[C]
        reach = float(v.max())
        xc, yc, zc = x[C], y[C], z[C]
        table = _sq_dist(xc[None, :], yc[None, :], zc[None, :], xc[:, None], yc[:, None], zc[:, None])
        picks = []
        k0 = k
        while k < m:
            j = int(v.argmax())
            if v[j] <= tau:
                break
            picks.append(j)
            k += 1
            np.minimum(v, table[j], out=v)
        if not picks:  # the farthest point ties with one outside C: take the lowest such index
            j = int(best.argmax())
            out[k] = j
            k += 1
            np.minimum(best, _sq_dist(x, y, z, x[j], y[j], z[j]), out=best)
            continue
        S = C[np.asarray(picks)]
        out[k0:k] = S
        _apply_samples(best, x, y, z, S, reach, h, nx, ny, cx, cy, by_cell, cell_start)
        best[C] = v
    return out


def _apply_samples(
    best: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    z: np.ndarray,
    S: np.ndarray,
    reach: float,
    h: float,
    nx: int,
    ny: int,
    cx: np.ndarray,
    cy: np.ndarray,
    by_cell: np.ndarray,
    cell_start: np.ndarray,
) -> None:
    """best ← min(best, distance² to each sample in S), visiting only the grid cells within
    √reach of a sample (a superset of the points that can change: each has best ≤ reach).

    A sample whose cells hold a large part of the cloud sweeps it all (contiguous arithmetic is
    about ten times cheaper per point than gathering); the others gather their cells' points.
    """
    n = len(best)
    rc = int(np.ceil((np.sqrt(reach) * (1.0 + 1e-5) + 1e-9) / h))
    if rc >= max(nx, ny) and len(S) <= 4:  # early samples change most of the cloud
        wide, S_near = S, S[:0]
    else:
        w = np.arange(-rc, rc + 1)
        rows = cy[S][:, None] + w[None, :]  # |S| × (2rc+1) grid rows, each a contiguous run of cells
        inside = (rows >= 0) & (rows < ny)
        np.minimum(np.maximum(rows, 0, out=rows), ny - 1, out=rows)
        rows *= nx
        a = cell_start[rows + np.maximum(cx[S] - rc, 0)[:, None]]
        b = cell_start[rows + np.minimum(cx[S] + rc, nx - 1)[:, None] + 1]
        b[~inside] = a[~inside]
        per_sample = (b - a).sum(axis=1)
        near = per_sample <= 0.1 * n
        wide, S_near = S[~near], S[near]
        a, b, per_sample = a[near].ravel(), b[near].ravel(), per_sample[near]
    for s in wide:
        np.minimum(best, _sq_dist(x, y, z, x[s], y[s], z[s]), out=best)
    if len(S_near) == 0:
        return
    pos, _ = _concat_ranges(a, b)
    if len(pos) == 0:
        return
    idx = by_cell[pos]
    who = np.repeat(S_near, per_sample)
    np.minimum.at(best, idx, _sq_dist(x[idx], y[idx], z[idx], x[who], y[who], z[who]))


def sample_cloud(
    cloud: np.ndarray, m: int, voxel_m: float | None = 0.008, rng: np.random.Generator | None = None, extra: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """M × 6 by voxel thinning then exact FPS from a random start (independent per frame, as in
    the paper); ``voxel_m=None`` is exact FPS of the whole cloud."""
    idx = np.arange(len(cloud)) if voxel_m is None else voxel_thin(cloud[:, :3], voxel_m)
    if len(idx) < m:  # too thin: thin less
        idx = np.arange(len(cloud))
    start = 0 if rng is None else int(rng.integers(0, len(idx)))
    pick = idx[farthest_point_sample(cloud[idx, :3], m, start)]
    return cloud[pick], (None if extra is None else extra[pick])
