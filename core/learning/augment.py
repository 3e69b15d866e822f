"""Rotation / flip / scale augmentation (RWTH section 3.4), one parameter set per recording.

Every frame of a recording gets the same transform, so no artificial motion is added; only XYZ
changes (about the mould frame's origin, the mould's centre in the examples), colour is kept.
The paper's scale "v ∈ {0, 1}" cannot be meant literally (0 collapses the scene); v is drawn
from [0.8, 1.2] here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class AugmentParams:
    theta_rad: float = 0.0
    flip_x: int = 1  # a ∈ {−1, 1}
    flip_y: int = 1  # b ∈ {−1, 1}
    scale: float = 1.0  # v

    @classmethod
    def draw(cls, rng: np.random.Generator, scale_range: tuple[float, float] = (0.8, 1.2)) -> "AugmentParams":
        return cls(
            float(rng.uniform(0.0, 2.0 * np.pi)), int(rng.choice([-1, 1])), int(rng.choice([-1, 1])), float(rng.uniform(*scale_range))
        )

    def matrix(self) -> np.ndarray:
        """R_z(θ) · F(a, b) · S(v), as in the paper's equation (1)."""
        c, s = np.cos(self.theta_rad), np.sin(self.theta_rad)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return R @ np.diag([self.flip_x, self.flip_y, 1.0]) @ (self.scale * np.eye(3))

    def apply(self, clouds: np.ndarray) -> np.ndarray:
        """Transform the XYZ of ``(..., 6)`` clouds; RGB passes through."""
        out = np.array(clouds, dtype=np.float32, copy=True)
        out[..., :3] = out[..., :3] @ self.matrix().T.astype(np.float32)
        return out
