"""Sampling ruckig trajectories for all times at once.

A ruckig profile is, per degree of freedom, up to seven phases of constant jerk whose start
states ruckig reports (``profiles[section][dof]``: ``t``, ``j``, ``a``, ``v``, ``p``). Evaluating the
cubic of each phase in numpy gives the same numbers as ``Trajectory.at_time`` for every sample
together, which matters for 126 synchronized axes at 500 Hz (one ``at_time`` per sample returns
Python lists of 126 floats three times). Profiles with a pre-brake or pre-acceleration phase
(only when a start state violates the limits) are sampled with ``at_time`` instead.
"""

from __future__ import annotations

import numpy as np
from ruckig import Trajectory as RuckigTrajectory


def sample_ruckig(trajectory: RuckigTrajectory, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity, acceleration (each K × dof) of a one-section ruckig trajectory at ``times``."""
    times = np.asarray(times, dtype=float)
    profiles = trajectory.profiles
    if len(profiles) != 1 or any(p.brake.duration > 0.0 or p.accel.duration > 0.0 for p in profiles[0]):
        return _sample_at_time(trajectory, times)
    return _phases(profiles[0], times)


def _phases(dofs, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate every DoF's seven constant-jerk phases at times ``t`` (K) → three K × dof arrays."""
    durations = np.array([p.t for p in dofs], dtype=float)  # dof × 7
    edges = np.cumsum(durations, axis=1)  # phase ends
    starts = np.concatenate([np.zeros((len(dofs), 1)), edges], axis=1)  # dof × 8
    # after the last phase the final state continues without jerk (ruckig extends it the same way)
    jerk = np.concatenate([np.array([p.j for p in dofs], dtype=float), np.zeros((len(dofs), 1))], axis=1)
    a = np.array([[*p.a[:7], p.af] for p in dofs], dtype=float)
    v = np.array([[*p.v[:7], p.vf] for p in dofs], dtype=float)
    x = np.array([[*p.p[:7], p.pf] for p in dofs], dtype=float)
    phase = np.stack([np.searchsorted(e, t, side="right") for e in edges], axis=1)  # K × dof, 0..7
    flat = np.arange(len(dofs))[None, :] * 8 + phase
    tau = t[:, None] - starts.ravel()[flat]
    j0, a0, v0, x0 = (arr.ravel()[flat] for arr in (jerk, a, v, x))
    position = x0 + tau * (v0 + tau * (a0 / 2.0 + tau * j0 / 6.0))
    velocity = v0 + tau * (a0 + tau * j0 / 2.0)
    acceleration = a0 + tau * j0
    return position, velocity, acceleration


def _sample_at_time(trajectory: RuckigTrajectory, times: np.ndarray):
    rows = [trajectory.at_time(float(t)) for t in times]
    position = np.array([r[0] for r in rows], dtype=float)
    velocity = np.array([r[1] for r in rows], dtype=float)
    acceleration = np.array([r[2] for r in rows], dtype=float)
    return position, velocity, acceleration
