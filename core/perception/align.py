"""Stream alignment and deprojection: depth + colour → an N × 6 cloud (XYZ [m] + RGB 0..1).

The colour of each depth pixel is looked up where that pixel's 3-D point projects into the
colour image (colour aligned to depth), so every valid depth pixel gives one point; the paper's
first two preprocessing steps. Vectorised numpy. The preprocessing keeps its points as 3 × N
rows (``colors_at``): a 3 × 3 transform of contiguous rows is about three times faster than of
N × 3 rows and, for a 3 × 3 matrix, rounds the same.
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


def colors_at(points_depth_T: np.ndarray, color: np.ndarray, color_intr: Intrinsics,
              T_depth_color: np.ndarray) -> np.ndarray:
    """N × 3 uint8 colour of 3 × N depth-camera points [m] (0 where one projects outside the
    colour image): each point is projected into the colour camera and its nearest pixel read."""
    T_color_depth = np.linalg.inv(T_depth_color).astype(np.float32)
    p = T_color_depth[:3, :3] @ points_depth_T + T_color_depth[:3, 3:4]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.rint(p[0] / p[2] * color_intr.fx + color_intr.cx)
        v = np.rint(p[1] / p[2] * color_intr.fy + color_intr.cy)
    inside = (u >= 0) & (u < color_intr.width) & (v >= 0) & (v < color_intr.height)  # NaN fails every test
    if color.shape[0] < color_intr.height or color.shape[1] < color_intr.width:
        raise ValueError(f"colour image {color.shape[1]} x {color.shape[0]} is smaller than its intrinsics' "
                         f"{color_intr.width} x {color_intr.height}")
    stride = color.shape[1]
    flat = np.ascontiguousarray(color).reshape(-1, color.shape[2])
    if inside.all():
        return np.take(flat, v.astype(np.intp) * stride + u.astype(np.intp), axis=0)
    out = np.zeros((points_depth_T.shape[1], color.shape[2]), dtype=color.dtype)
    out[inside] = np.take(flat, v[inside].astype(np.intp) * stride + u[inside].astype(np.intp), axis=0)
    return out


def align_color_to_depth(points_depth: np.ndarray, color: np.ndarray, color_intr: Intrinsics,
                         T_depth_color: np.ndarray) -> np.ndarray:
    """H × W × 3 uint8 colour for each depth pixel (0 where it projects outside the colour image)."""
    pts = np.asarray(points_depth, dtype=np.float32)
    rgb = colors_at(np.ascontiguousarray(pts.reshape(-1, 3).T), color, color_intr, T_depth_color)
    return rgb.reshape(pts.shape[:-1] + (3,))


def to_world(points_camera: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    T = np.asarray(T_world_camera, dtype=np.float32)
    return points_camera @ T[:3, :3].T + T[:3, 3]
