"""RGB-D frame → fixed-size coloured point cloud, the paper's preprocessing (section 3.3).

align colour to depth → deproject to N × 6 (XYZ [m] world, RGB 0..1) → drop non-finite and
duplicate points → crop to the mould's axis-aligned box → farthest-point-sample to M points.
The crop is applied to the pixel mask before the clean-up (it is a per-point test, so the result
is the same and the clean-up sees 10× fewer points). FPS runs on a voxel-thinned cloud (one
point per ``voxel_m`` cell, the cell's first point): FPS picks points at least about the
sampling spacing apart anyway, so thinning below that spacing changes little and makes the
per-frame cost fit the camera's 33 ms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .align import align_color_to_depth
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
        lo, hi = np.asarray(self.lo, np.float32), np.asarray(self.hi, np.float32)
        return np.all((p >= lo) & (p <= hi), axis=-1)


def rgbd_to_cloud(depth: np.ndarray, color: np.ndarray, depth_intr: Intrinsics, color_intr: Intrinsics | None,
                  T_depth_color: np.ndarray | None, T_world_camera: np.ndarray, depth_scale: float,
                  box: Box | None = None, extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """N × 6 float32 cloud (world XYZ, RGB 0..1) of the valid, unique depth pixels inside ``box``.

    ``color`` is the colour camera's image (aligned here) or, when ``color_intr`` is None,
    already aligned to depth. ``extra`` (H × W, e.g. the simulator's labels) is carried along.
    """
    v, u = np.nonzero(depth)
    z = depth[v, u].astype(np.float32) * np.float32(depth_scale)
    cam = np.column_stack([(u.astype(np.float32) - np.float32(depth_intr.cx)) * (z / np.float32(depth_intr.fx)),
                           (v.astype(np.float32) - np.float32(depth_intr.cy)) * (z / np.float32(depth_intr.fy)), z])
    T = np.asarray(T_world_camera, dtype=np.float32)
    xyz = cam @ T[:3, :3].T + T[:3, 3]
    keep = np.isfinite(xyz).all(axis=1)
    if box is not None:
        keep &= box.contains(xyz)
    v, u, cam, xyz = v[keep], u[keep], cam[keep], xyz[keep]
    if color_intr is None:
        rgb = color[v, u]
    else:
        rgb = align_color_to_depth(cam[None], color, color_intr, T_depth_color)[0]
    cloud = np.concatenate([xyz, rgb.astype(np.float32) / 255.0], axis=1)
    cloud, first = unique_points(cloud)
    carried = None if extra is None else extra[v, u][first]
    return cloud, carried


def unique_points(cloud: np.ndarray, resolution_m: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Drop points whose XYZ repeats at ``resolution_m`` (keeps the first); returns (cloud, kept index)."""
    if len(cloud) == 0:
        return cloud, np.zeros(0, dtype=np.int64)
    key = _cell_keys(cloud[:, :3], resolution_m)
    _, first = np.unique(key, return_index=True)
    first.sort()
    return cloud[first], first


def _cell_keys(xyz: np.ndarray, cell_m: float) -> np.ndarray:
    q = np.floor(xyz / cell_m).astype(np.int64)
    q -= q.min(axis=0)
    return (q[:, 0] << 42) | (q[:, 1] << 21) | q[:, 2]


def voxel_thin(xyz: np.ndarray, voxel_m: float) -> np.ndarray:
    """Index of one point per occupied voxel (the first in each)."""
    _, first = np.unique(_cell_keys(xyz, voxel_m), return_index=True)
    return np.sort(first)


def farthest_point_sample(xyz: np.ndarray, m: int, start: int = 0) -> np.ndarray:
    """Indices of ``m`` points by farthest-point sampling (exact, O(N·m), float32 in place).

    With fewer than ``m`` points, every point is taken and the rest repeats from the start, so
    the output always has ``m`` rows.
    """
    n = len(xyz)
    if n == 0:
        raise ValueError("farthest_point_sample: empty cloud")
    if n <= m:
        return np.resize(np.arange(n), m)
    p = np.ascontiguousarray(xyz, dtype=np.float32)
    x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    best = np.full(n, np.inf, dtype=np.float32)
    d = np.empty(n, dtype=np.float32)
    t = np.empty(n, dtype=np.float32)
    out = np.empty(m, dtype=np.int64)
    i = start
    for k in range(m):
        out[k] = i
        np.subtract(x, x[i], out=d)
        np.multiply(d, d, out=d)
        np.subtract(y, y[i], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.subtract(z, z[i], out=t)
        np.multiply(t, t, out=t)
        d += t
        np.minimum(best, d, out=best)
        i = int(best.argmax())
    return out


def sample_cloud(cloud: np.ndarray, m: int, voxel_m: float | None = 0.008, rng: np.random.Generator | None = None,
                 extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """M × 6 by voxel thinning then FPS from a random start (independent per frame, as in the paper)."""
    idx = np.arange(len(cloud)) if voxel_m is None else voxel_thin(cloud[:, :3], voxel_m)
    if len(idx) < m:  # too thin: thin less
        idx = np.arange(len(cloud))
    start = 0 if rng is None else int(rng.integers(0, len(idx)))
    pick = idx[farthest_point_sample(cloud[idx, :3], m, start)]
    return cloud[pick], (None if extra is None else extra[pick])
