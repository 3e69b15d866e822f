"""Lens distortion of a RealSense stream, removed by remapping each image to its pinhole model.

The project's preprocessing (``align``, ``cloud``, the person detector) works on pinhole images
(``Intrinsics``: fx, fy, cx, cy and nothing else). A live camera's streams come with a
distortion model and five coefficients; a colour imager's are large enough to move a pixel by
several px at the image corners. So each stream is resampled once per frame onto the pinhole
grid of its own fx, fy, cx, cy: for every pinhole pixel the distorted pixel it corresponds to is
precomputed (``remap_grid``) and looked up (nearest for depth, so no depth is invented across
an edge; bilinear for colour). The models and the coefficient order are the RealSense SDK's
(``k1, k2, p1, p2, k3`` for the Brown-Conrady family, ``k1..k4`` for Kannala-Brandt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera_model import Intrinsics

MODELS = ("none", "brown_conrady", "modified_brown_conrady", "inverse_brown_conrady", "kannala_brandt4", "ftheta")


@dataclass(frozen=True)
class Lens:
    model: str = "none"
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"lens distortion model {self.model!r} is not supported (known: {', '.join(MODELS)})")

    @property
    def is_pinhole(self) -> bool:
        return self.model == "none" or not any(self.coeffs)

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal normalised image coordinates (X/Z, Y/Z) → where the lens puts them (normalised)."""
        c = np.asarray(self.coeffs, dtype=np.float64)
        if self.is_pinhole:
            return x, y
        if self.model in ("brown_conrady", "modified_brown_conrady"):
            return _brown_conrady(x, y, c, modified=self.model == "modified_brown_conrady")
        if self.model == "inverse_brown_conrady":
            # the coefficients map distorted → ideal: invert by fixed-point iteration (converges for
            # the distortions of these cameras; it stops once every point moves less than 1e-12 of
            # the focal length, at most 200 steps — strong barrel distortion at the corners needs ~60)
            xd, yd = x.copy(), y.copy()
            for _ in range(200):
                ux, uy = _brown_conrady(xd, yd, c, modified=False)
                xd, yd = xd - (ux - x), yd - (uy - y)
                if max(float(np.abs(ux - x).max(initial=0.0)), float(np.abs(uy - y).max(initial=0.0))) < 1e-12:
                    break
            return xd, yd
        r = np.maximum(np.hypot(x, y), 1e-12)
        if self.model == "kannala_brandt4":
            theta = np.arctan(r)
            t2 = theta * theta
            rd = theta * (1 + t2 * (c[0] + t2 * (c[1] + t2 * (c[2] + t2 * c[3]))))
        else:  # ftheta: one coefficient, the field of view
            rd = np.arctan(2.0 * r * np.tan(c[0] / 2.0)) / c[0]
        return x * rd / r, y * rd / r


def _brown_conrady(x: np.ndarray, y: np.ndarray, c: np.ndarray, modified: bool) -> tuple[np.ndarray, np.ndarray]:
    r2 = x * x + y * y
    f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2
    xr, yr = x * f, y * f
    tx, ty = (xr, yr) if modified else (x, y)  # RealSense's modified variant applies tangential terms after radial
    return (xr + 2.0 * c[2] * tx * ty + c[3] * (r2 + 2.0 * tx * tx), yr + 2.0 * c[3] * tx * ty + c[2] * (r2 + 2.0 * ty * ty))


def remap_grid(intr: Intrinsics, lens: Lens) -> tuple[np.ndarray, np.ndarray]:
    """(map_x, map_y) float32 H × W: the distorted pixel each pinhole pixel of ``intr`` sees."""
    u, v = np.meshgrid(np.arange(intr.width, dtype=np.float64), np.arange(intr.height, dtype=np.float64))
    xd, yd = lens.distort((u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy)
    return (xd * intr.fx + intr.cx).astype(np.float32), (yd * intr.fy + intr.cy).astype(np.float32)


class Undistorter:
    """Resamples images of one stream onto its pinhole grid; a no-op for a pinhole lens."""

    def __init__(self, intr: Intrinsics, lens: Lens, nearest: bool) -> None:
        import cv2

        self.active = not lens.is_pinhole
        self._interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
        if self.active:
            map_x, map_y = remap_grid(intr, lens)
            self._maps = cv2.convertMaps(map_x, map_y, cv2.CV_16SC2, nninterpolation=nearest)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if not self.active:
            return image
        import cv2

        return cv2.remap(image, self._maps[0], self._maps[1], self._interp, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
