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


def colors_at(points_depth_T: np.ndarray, color: np.ndarray, color_intr: Intrinsics, T_depth_color: np.ndarray) -> np.ndarray:
    """N × 3 uint8 colour of 3 × N depth-camera points [m] (0 where one projects outside the
    colour image): each point is projected into the colour camera and its nearest pixel read."""
    T_color_depth = np.linalg.inv(T_depth_color).astype(np.float32)
    p = T_color_depth[:3, :3] @ points_depth_T + T_color_depth[:3, 3:4]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.rint(p[0] / p[2] * color_intr.fx + color_intr.cx)
        v = np.rint(p[1] / p[2] * color_intr.fy + color_intr.cy)
    inside = (u >= 0) & (u < color_intr.width) & (v >= 0) & (v < color_intr.height)  # NaN fails every test
    if color.shape[0] < color_intr.height or color.shape[1] < color_intr.width:
        raise ValueError(
            f"colour image {color.shape[1]} x {color.shape[0]} is smaller than its intrinsics' {color_intr.width} x {color_intr.height}"
        )
    stride = color.shape[1]
    flat = np.ascontiguousarray(color).reshape(-1, color.shape[2])
    if inside.all():
        return np.take(flat, v.astype(np.intp) * stride + u.astype(np.intp), axis=0)
    out = np.zeros((points_depth_T.shape[1], color.shape[2]), dtype=color.dtype)
    out[inside] = np.take(flat, v[inside].astype(np.intp) * stride + u[inside].astype(np.intp), axis=0)
    return out


def align_color_to_depth(points_depth: np.ndarray, color: np.ndarray, color_intr: Intrinsics, T_depth_color: np.ndarray) -> np.ndarray:
    """H × W × 3 uint8 colour for each depth pixel (0 where it projects outside the colour image)."""
    pts = np.asarray(points_depth, dtype=np.float32)
    rgb = colors_at(np.ascontiguousarray(pts.reshape(-1, 3).T), color, color_intr, T_depth_color)
    return rgb.reshape(pts.shape[:-1] + (3,))


def to_world(points_camera: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    T = np.asarray(T_world_camera, dtype=np.float32)
    return points_camera @ T[:3, :3].T + T[:3, 3]


class ColorLookup:
    """``align_color_to_depth`` for one fixed pair of cameras (a live camera's every frame): the
    depth pixels' rays are turned into the colour camera once, so a frame costs a scale, a shift
    and a projection per pixel instead of a deprojection and a 3 × 3 transform. The same nearest
    pixels as ``deproject`` + ``colors_at`` (up to float32 rounding at half-pixel ties)."""

    def __init__(self, depth_intr: Intrinsics, color_intr: Intrinsics, T_depth_color: np.ndarray) -> None:
        u = (np.arange(depth_intr.width, dtype=np.float32) - np.float32(depth_intr.cx)) / np.float32(depth_intr.fx)
        v = (np.arange(depth_intr.height, dtype=np.float32) - np.float32(depth_intr.cy)) / np.float32(depth_intr.fy)
        uu, vv = np.meshgrid(u, v)
        rays = np.stack([uu.ravel(), vv.ravel(), np.ones(uu.size, dtype=np.float32)])
        T_color_depth = np.linalg.inv(T_depth_color).astype(np.float32)
        self.turned = np.ascontiguousarray(T_color_depth[:3, :3] @ rays)  # 3 × N
        self.shift = T_color_depth[:3, 3]
        self.depth_intr, self.color_intr = depth_intr, color_intr

    def __call__(self, depth: np.ndarray, color: np.ndarray, depth_scale: float) -> np.ndarray:
        """H × W × 3 uint8 colour for each depth pixel (0 where none or outside the colour image).

        Each pixel's colour coordinates are computed in place in float32 and the look-up is
        OpenCV's nearest-pixel remap (which rounds half to even, as ``np.rint`` does, and reads 0
        outside the image): a seventh of numpy's masked gather at 848 × 480, where this was most
        of a live frame's work."""
        import cv2

        ci, di = self.color_intr, self.depth_intr
        if color.shape[0] < ci.height or color.shape[1] < ci.width:
            raise ValueError(f"colour image {color.shape[1]} x {color.shape[0]} is smaller than its intrinsics' {ci.width} x {ci.height}")
        z = depth.reshape(-1).astype(np.float32)
        z *= np.float32(depth_scale)
        a, shift = self.turned, self.shift
        w = a[2] * z
        w += shift[2]
        with np.errstate(invalid="ignore", divide="ignore"):
            u = a[0] * z
            u += shift[0]
            u /= w
            u *= np.float32(ci.fx)
            u += np.float32(ci.cx)
            v = a[1] * z
            v += shift[1]
            v /= w
            v *= np.float32(ci.fy)
            v += np.float32(ci.cy)
        u[z == 0] = -1.0  # no depth: no colour
        image = np.ascontiguousarray(color[: ci.height, : ci.width])
        return cv2.remap(
            image,
            u.reshape(di.height, di.width),
            v.reshape(di.height, di.width),
            cv2.INTER_NEAREST,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
