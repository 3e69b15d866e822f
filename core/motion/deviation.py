"""How far TCP samples are from a reference path: the nearest point on the reference polyline.

Validation compares a trajectory (planned or recorded) with the geometric tool path it should
follow. The reference is a polyline of positions, optionally with orientations; a sample's
deviation is its distance to the nearest point on any segment, and its orientation deviation the
angle to the reference orientation interpolated (nlerp) at that point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

NEAREST_VERTICES = 4  # segments next to this many nearest vertices are searched per sample


@dataclass
class Deviation:
    distance: np.ndarray  # K [m]
    angle: np.ndarray | None  # K [rad], when the reference has orientations
    segment: np.ndarray  # K index of the nearest reference segment (start vertex)


def path_deviation(
    positions: np.ndarray,
    reference: np.ndarray,
    *,
    rotations: np.ndarray | None = None,
    reference_rotations: np.ndarray | None = None,
) -> Deviation:
    """Distance (and angle) of each of K positions from the reference polyline of M points.

    The nearest point is searched on the segments that touch the sample's nearest reference
    vertices, which finds the true nearest segment whenever the reference is sampled more finely
    than its curvature changes (as tool paths are); a single segment is handled exactly.

    Args:
        positions: K × 3 sample positions [m].
        reference: M × 3 reference polyline [m], M ≥ 1.
        rotations: K × 3 × 3 sample orientations (with ``reference_rotations``: M × 3 × 3).
    """
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    reference = np.atleast_2d(np.asarray(reference, dtype=float))
    M = reference.shape[0]
    if M == 1:
        distance = np.linalg.norm(positions - reference[0], axis=1)
        segment = np.zeros(len(positions), dtype=int)
        lam = np.zeros(len(positions))
        a_idx = b_idx = segment
    else:
        k = min(NEAREST_VERTICES, M)
        _, nearest = cKDTree(reference).query(positions, k=k)
        nearest = np.asarray(nearest).reshape(len(positions), k)
        # candidate segments (start vertex index) on both sides of each nearest vertex
        starts = np.clip(np.concatenate([nearest - 1, nearest], axis=1), 0, M - 2)
        a = reference[starts]
        b = reference[starts + 1]
        ab = b - a
        length2 = np.maximum(np.einsum("kcj,kcj->kc", ab, ab), 1e-300)
        lam_all = np.clip(np.einsum("kcj,kcj->kc", positions[:, None, :] - a, ab) / length2, 0.0, 1.0)
        closest = a + lam_all[..., None] * ab
        d_all = np.linalg.norm(positions[:, None, :] - closest, axis=2)
        best = np.argmin(d_all, axis=1)
        rows = np.arange(len(positions))
        distance = d_all[rows, best]
        segment = starts[rows, best]
        lam = lam_all[rows, best]
        a_idx, b_idx = segment, segment + 1
    angle = None
    if rotations is not None and reference_rotations is not None:
        quats = Rotation.from_matrix(np.asarray(reference_rotations, dtype=float)).as_quat()
        qa, qb = quats[a_idx], quats[b_idx]
        qb = np.where((np.einsum("ij,ij->i", qa, qb) < 0.0)[:, None], -qb, qb)
        q_ref = (1.0 - lam)[:, None] * qa + lam[:, None] * qb
        q_ref /= np.linalg.norm(q_ref, axis=1, keepdims=True)
        q_sample = Rotation.from_matrix(np.asarray(rotations, dtype=float)).as_quat()
        dot = np.abs(np.einsum("ij,ij->i", q_ref, q_sample))
        angle = 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))
    return Deviation(distance, angle, segment)
