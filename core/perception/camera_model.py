"""Camera models: D455-like pinhole intrinsics, poses, and the stereo depth noise model.

The sim camera stands in for an Intel RealSense D455 looking down on the cell, so its numbers
are the D455's: 848 × 480 depth at about 87° × 58°, colour at about 90° × 65° mounted 59 mm
beside the left imager, depth in millimetres (depth_scale 0.001 m). The noise follows a stereo
camera's physics: the depth error grows with z² / (f · baseline), pixels seen at grazing angles
drop out, and depth is quantised to the depth unit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

D455_BASELINE_M = 0.095  # between the two IR imagers
D455_COLOR_OFFSET_M = 0.059  # colour imager to the left IR imager, along camera x
D455_DEPTH_SCALE_M = 0.001


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics [px] of a width × height image; OpenCV convention (x right, y down, z forward)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float, vfov_deg: float) -> "Intrinsics":
        fx = width / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
        fy = height / (2.0 * math.tan(math.radians(vfov_deg) / 2.0))
        return cls(width, height, fx, fy, (width - 1) / 2.0, (height - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "Intrinsics":
        """The same field of view at another resolution (tests use small images)."""
        w, h = max(1, round(self.width * factor)), max(1, round(self.height * factor))
        sx, sy = w / self.width, h / self.height
        return Intrinsics(w, h, self.fx * sx, self.fy * sy, (self.cx + 0.5) * sx - 0.5, (self.cy + 0.5) * sy - 0.5)

    def as_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy}


def d455_depth(scale: float = 1.0) -> Intrinsics:
    return Intrinsics.from_fov(848, 480, 87.0, 58.0).scaled(scale)


def d455_color(scale: float = 1.0) -> Intrinsics:
    return Intrinsics.from_fov(848, 480, 90.0, 65.0).scaled(scale)


def look_at(eye, target, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """T_world_camera for a camera at ``eye`` [m] looking at ``target``; image y points along −up."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the up vector is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye
    return T


def color_from_depth_camera(offset_m: float = D455_COLOR_OFFSET_M) -> np.ndarray:
    """T_depth_color: the colour imager sits ``offset_m`` along the depth camera's x axis."""
    T = np.eye(4)
    T[0, 3] = offset_m
    return T


@dataclass(frozen=True)
class DepthNoise:
    """A stereo depth camera's errors.

    ``sigma_z = z² · subpixel / (fx · baseline)`` (D455: 0.08 px subpixel, 95 mm baseline: about
    2 mm at 1 m); a pixel whose surface is seen more obliquely than ``max_incidence_deg`` returns
    no depth, as does a random ``dropout`` fraction; the result is rounded to the depth unit.
    """

    subpixel_px: float = 0.08
    baseline_m: float = D455_BASELINE_M
    max_incidence_deg: float = 80.0
    dropout: float = 0.002
    min_range_m: float = 0.4
    max_range_m: float = 6.0

    def describe(self) -> str:
        return (
            f"sigma_z = z^2 * {self.subpixel_px} px / (fx * {self.baseline_m} m); no depth beyond "
            f"{self.max_incidence_deg} deg incidence, outside {self.min_range_m}-{self.max_range_m} m, "
            f"and at {self.dropout:.1%} random pixels; quantised to the depth unit"
        )

    def apply(self, z: np.ndarray, cos_incidence: np.ndarray, fx: float, rng: np.random.Generator) -> np.ndarray:
        """Noisy z [m] (NaN where the camera returns nothing) from true z [m] and |cos| of incidence."""
        z = np.asarray(z, dtype=np.float64)
        sigma = z * z * self.subpixel_px / (fx * self.baseline_m)
        noisy = z + rng.standard_normal(z.shape) * np.where(np.isfinite(sigma), sigma, 0.0)
        lost = (~np.isfinite(z)) | (cos_incidence < math.cos(math.radians(self.max_incidence_deg)))
        lost |= (z < self.min_range_m) | (z > self.max_range_m) | (rng.random(z.shape) < self.dropout)
        return np.where(lost, np.nan, noisy)


def depth_to_units(z_m: np.ndarray, depth_scale: float = D455_DEPTH_SCALE_M) -> np.ndarray:
    """Depth image in uint16 units (0 = no depth), as a RealSense stream carries it."""
    units = np.rint(np.nan_to_num(z_m, nan=0.0) / depth_scale)
    return np.clip(units, 0, 65535).astype(np.uint16)
