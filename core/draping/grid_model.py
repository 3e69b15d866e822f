"""What the grid tool is, as the driver checks it: cups, actuator limits, interlinks.

The driver knows strokes only (one linear actuator per cup). An interlink of length L joins
each pair of neighbouring cups; with the actuators near vertical, two neighbours at pitch p are
sqrt(p² + Δs²) apart, so the link allows a stroke difference of at most sqrt(L² − p²).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from drapecell.core.limits import (
    GRID_ACTUATOR_ACCELERATION_M_S2,
    GRID_ACTUATOR_JERK_M_S3,
    GRID_ACTUATOR_SPEED_M_S,
    GRID_COLS,
    GRID_INTERLINK_LENGTH_M,
    GRID_PITCH_M,
    GRID_ROWS,
    GRID_STROKE_M,
    JointLimits,
)


@dataclass(frozen=True)
class GridModel:
    """rows × cols actuators, row-major (index = row · cols + col) [m, m/s, m/s², m/s³]."""

    rows: int = GRID_ROWS
    cols: int = GRID_COLS
    pitch_m: float = GRID_PITCH_M
    stroke_m: float = GRID_STROKE_M
    max_speed_m_s: float = GRID_ACTUATOR_SPEED_M_S
    max_acceleration_m_s2: float = GRID_ACTUATOR_ACCELERATION_M_S2
    max_jerk_m_s3: float = GRID_ACTUATOR_JERK_M_S3
    interlink_m: float = GRID_INTERLINK_LENGTH_M

    def __post_init__(self) -> None:
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"grid needs at least 1 × 1 cups, got {self.rows} × {self.cols}")
        if not self.interlink_m > self.pitch_m > 0:
            raise ValueError(f"interlink length {self.interlink_m} m must exceed the pitch {self.pitch_m} m")

    @property
    def size(self) -> int:
        return self.rows * self.cols

    @property
    def max_stroke_difference_m(self) -> float:
        """The largest stroke difference an interlink allows between neighbours [m]."""
        return float(np.sqrt(self.interlink_m**2 - self.pitch_m**2))

    @cached_property
    def neighbours(self) -> np.ndarray:
        """(P, 2) index pairs of cups joined by an interlink (along rows, then along columns)."""
        idx = np.arange(self.size).reshape(self.rows, self.cols)
        pairs = [np.c_[idx[:, :-1].ravel(), idx[:, 1:].ravel()], np.c_[idx[:-1, :].ravel(), idx[1:, :].ravel()]]
        return np.vstack(pairs)

    def names(self) -> tuple[str, ...]:
        return tuple(f"cup_r{r}_c{c}" for r in range(self.rows) for c in range(self.cols))

    def limits(self) -> JointLimits:
        n = self.size
        return JointLimits(
            self.names(),
            np.zeros(n),
            np.full(n, self.stroke_m),
            np.full(n, self.max_speed_m_s),
            np.full(n, self.max_acceleration_m_s2),
            np.full(n, self.max_jerk_m_s3),
        )

    def label(self, index: int) -> str:
        return f"cup {index} (row {index // self.cols}, col {index % self.cols})"

    def interlink_problem(self, strokes: np.ndarray, slack_m: float = 1e-9) -> str:
        """'' if every interlink holds for ``strokes`` (K × N or N), else where it first breaks."""
        s = np.atleast_2d(strokes)
        a, b = self.neighbours[:, 0], self.neighbours[:, 1]
        diff = np.abs(s[:, a] - s[:, b])
        over = diff > self.max_stroke_difference_m + slack_m
        if not over.any():
            return ""
        k, p = np.argwhere(over)[0]
        return (
            f"interlink between {self.label(int(a[p]))} and {self.label(int(b[p]))} would stretch at sample {k}: "
            f"stroke difference {diff[k, p] * 1000:.1f} mm > {self.max_stroke_difference_m * 1000:.1f} mm allowed"
        )


def stroke_problem(
    s: np.ndarray,
    dt: float,
    model: GridModel,
    max_speed: np.ndarray,
    max_acceleration: np.ndarray,
    max_jerk: np.ndarray,
    slack: float = 1e-6,
) -> str:
    """'' if sampled strokes (K × N) keep the stroke range, the given speed, acceleration and jerk
    bounds (finite differences, which never exceed a bound the sampled profile keeps) and every
    interlink; else the first problem, naming sample and cup. The planner and the driver both use it."""
    outside = np.argwhere((s < -1e-12) | (s > model.stroke_m + 1e-12))
    if outside.size:
        k, i = outside[0]
        return f"stroke[{k}][{i}] = {s[k, i] * 1000:.1f} mm is outside the stroke 0..{model.stroke_m * 1000:.0f} mm ({model.label(int(i))})"
    for order, (bound, what, unit) in enumerate(
        ((max_speed, "speed", "mm/s"), (max_acceleration, "acceleration", "mm/s²"), (max_jerk, "jerk", "mm/s³")), 1
    ):
        if s.shape[0] <= order:
            break
        values = np.abs(np.diff(s, n=order, axis=0)) / dt**order
        ratio = values / np.asarray(bound, dtype=float)
        k, i = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, i] > 1 + slack:
            return (
                f"{what} {values[k, i] * 1000:.4g} {unit} at sample {k} on {model.label(int(i))} exceeds "
                f"the stated limit {bound[i] * 1000:.4g} {unit}"
            )
    return model.interlink_problem(s)
