"""Stream alignment and deprojection: depth + colour → an N × 6 cloud (XYZ [m] + RGB 0..1).

The colour of each depth pixel is looked up where that pixel's 3-D point projects into the
colour image (colour aligned to depth), so every valid depth pixel gives one point; the paper's
first two preprocessing steps. Vectorised numpy: about a millisecond per 848 × 480 frame.
"""

from __future__ import annotations

import numpy as np

from .camera_model import Intrinsics


def deproject(depth: np.ndarray, intr: Intrinsics, depth_scale: float) -> np.ndarray:
    """H × W × 3 points [m] in the depth camera frame; NaN where depth is 0 (no return)."""
    z = depth.astype(np.float32) * np.float32(depth_scale)
    z[depth == 0] = np.nan
    u = (np.arange(intr.width, dtype=np.float32) - np.float32(intr.cx)) / np.float32(intr.fx)
    v = (np.arange(intr.height, dtype=np.float32) - np.float32(intr.cy)) / np.float32(intr.fy)
    return np.stack([z * u[None, :], z * v[:, None], z], axis=-1)


def align_color_to_depth(points_depth: np.ndarray, color: np.ndarray, color_intr: Intrinsics,
                         T_depth_color: np.ndarray) -> np.ndarray:
    """H × W × 3 uint8 colour for each depth pixel (0 where it projects outside the colour image)."""
    T_color_depth = np.linalg.inv(T_depth_color).astype(np.float32)
    p = points_depth @ T_color_depth[:3, :3].T + T_color_depth[:3, 3]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.rint(p[..., 0] / p[..., 2] * color_intr.fx + color_intr.cx)
        v = np.rint(p[..., 1] / p[..., 2] * color_intr.fy + color_intr.cy)
    inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < color_intr.width) & (v >= 0) & (v < color_intr.height)
    out = np.zeros(points_depth.shape[:2] + (3,), dtype=np.uint8)
    out[inside] = color[v[inside].astype(np.intp), u[inside].astype(np.intp)]
    return out


def to_world(points_camera: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    T = np.asarray(T_world_camera, dtype=np.float32)
    return points_camera @ T[:3, :3].T + T[:3, 3]
