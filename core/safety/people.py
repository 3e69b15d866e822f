"""How far people are from the robot, and how fast the robot moves toward them.

The arm is a chain of capsules around its skeleton (joint origins, flange, TCP); a person is a
set of points (the points of them nearest the robot, as detectors report). The distance is the
smallest point-to-segment distance minus the capsule radius, which never overestimates the gap.
"""

from __future__ import annotations

import numpy as np

from ..limits import ROBOT_BODY_RADIUS_M


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each point (P × 3) to each segment a[k]–b[k] (K × 3) → P × K."""
    ab = b - a  # K × 3
    ap = points[:, None, :] - a[None, :, :]  # P × K × 3
    denom = np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-18)
    u = np.clip(np.einsum("pkj,kj->pk", ap, ab) / denom, 0.0, 1.0)
    closest = a[None] + u[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2)


def distance_to_robot(skeleton: np.ndarray, people_points: np.ndarray, radius: float = ROBOT_BODY_RADIUS_M) -> float:
    """Smallest gap between any person point and the robot's capsules [m] (≥ 0)."""
    if len(people_points) == 0:
        return float("inf")
    d = segment_distances(np.asarray(people_points, dtype=float), skeleton[:-1], skeleton[1:])
    return max(0.0, float(d.min()) - radius)


def skeleton_speed(skeleton_now: np.ndarray, skeleton_later: np.ndarray, dt: float) -> float:
    """Speed of the fastest skeleton point [m/s]: the robot speed v_r that SSM must assume."""
    return float(np.max(np.linalg.norm(skeleton_later - skeleton_now, axis=1)) / dt)
