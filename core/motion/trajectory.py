"""A sampled joint trajectory: what planners produce, drivers execute and validation checks.

Samples are uniform in time (``dt``), positions, velocities and accelerations given at each
sample, so a driver can follow it by interpolation and jerk is a finite difference of ``ddq``.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field

import numpy as np

from ..limits import JointLimits


@dataclass
class Trajectory:
    """K samples of ``dof`` joints at period ``dt`` [s]; ``limits`` are those it was planned for."""

    joint_names: tuple[str, ...]
    dt: float
    q: np.ndarray  # K × dof [rad]
    dq: np.ndarray  # K × dof [rad/s]
    ddq: np.ndarray  # K × dof [rad/s²]
    limits: JointLimits
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    actions: list[dict] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.q = np.atleast_2d(np.asarray(self.q, dtype=float))
        self.dq = np.atleast_2d(np.asarray(self.dq, dtype=float))
        self.ddq = np.atleast_2d(np.asarray(self.ddq, dtype=float))

    @property
    def samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def duration(self) -> float:
        return (self.samples - 1) * self.dt

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.samples) * self.dt

    def jerk(self) -> np.ndarray:
        """Finite-difference jerk (K-1 × dof) [rad/s³]."""
        return np.diff(self.ddq, axis=0) / self.dt

    def then(self, other: "Trajectory") -> "Trajectory":
        """This trajectory followed by ``other`` (which must start where this one ends)."""
        if other.joint_names != self.joint_names or not np.isclose(other.dt, self.dt):
            raise ValueError("trajectories to join must share joint names and dt")
        shift = self.samples - 1
        actions = self.actions + [{**a, "at": a["at"] + shift} for a in other.actions]
        return Trajectory(
            self.joint_names,
            self.dt,
            np.vstack([self.q, other.q[1:]]),
            np.vstack([self.dq, other.dq[1:]]),
            np.vstack([self.ddq, other.ddq[1:]]),
            self.limits,
            actions=actions,
        )


def hold(joint_names: tuple[str, ...], q: np.ndarray, dt: float, limits: JointLimits, samples: int = 1) -> Trajectory:
    """A trajectory that stays at ``q`` (the neutral element for :meth:`Trajectory.then`)."""
    q = np.tile(np.asarray(q, dtype=float), (samples, 1))
    zeros = np.zeros_like(q)
    return Trajectory(joint_names, dt, q, zeros, zeros.copy(), limits)
