"""Where the cups are: the grid tool's kinematics (FlexDraper section 4 and 7, simplified).

Each actuator hangs from a universal joint (its pivot) a fixed length above its cup's retracted
position; extending by e moves the cup along the actuator's axis. The axis tilts passively:
the ply and the interlinks pull it, so the planner chooses the tilt that puts each cup over its
target and checks it stays inside the joints' range; the driver only sets strokes. In the TCP
frame (z towards the mould, x along the columns, y along the rows) a cup is at
    c = pivot + (L0 + e)·a,   pivot = (x, y, −L0),
so a vertical actuator at e = 0 has its cup at z = 0 (SuctionGridSpec.cup_positions()).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..limits import GRID_MAX_TILT_RAD, GRID_PIVOT_LENGTH_M


@dataclass(frozen=True)
class CupLayout:
    """Cup grid positions (N, 3) in the TCP frame with cups retracted, row-major."""

    positions: np.ndarray
    pivot_length_m: float = GRID_PIVOT_LENGTH_M
    max_tilt_rad: float = float(GRID_MAX_TILT_RAD)

    @property
    def pivots(self) -> np.ndarray:
        return self.positions - np.array([0.0, 0.0, self.pivot_length_m])


def actuation_for(layout: CupLayout, targets_tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Strokes e (N,) [m], unit axes (N, 3) and tilts (N,) [rad] that put each cup at its target (TCP frame)."""
    reach = targets_tcp - layout.pivots
    length = np.linalg.norm(reach, axis=1)
    axes = reach / length[:, None]
    return length - layout.pivot_length_m, axes, np.arccos(np.clip(axes[:, 2], -1.0, 1.0))


def cup_positions(layout: CupLayout, T_base_tcp: np.ndarray, strokes: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Cup positions (N, 3) in base for a tool pose, strokes and actuator axes; for K poses
    (K × 4 × 4) and K rows of strokes (K × N), K × N × 3."""
    T = np.asarray(T_base_tcp, dtype=float)
    local = layout.pivots + (layout.pivot_length_m + np.asarray(strokes, dtype=float))[..., None] * axes
    return np.einsum("...ij,...cj->...ci", T[..., :3, :3], local) + T[..., None, :3, 3]
