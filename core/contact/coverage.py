"""Coverage: the share of a feature that a tool really pressed.

A feature is sampled where a person would judge it: an area or a fillet by its faces (each face's
centroid, weighted by its area), a sharp edge by points along its line. A sample is covered when
some mould point that the working face came within the pressing tolerance of (core.contact.force) lies
within ``radius`` of it. Fed with the contact of the executed motion, this is what the run
record reports per step; fed with the planned motion, what the planner aims for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

COVERAGE_RADIUS_M = 0.002  # a touched point this close covers a sample (about the face sampling)
LINE_SPACING_M = 0.002  # sampling of sharp edge lines


@dataclass
class FeatureSamples:
    feature_id: str
    points: np.ndarray  # N × 3 in base
    weight: np.ndarray  # N, area [m²] or length [m] each sample stands for


def feature_samples(feature, mesh) -> FeatureSamples:
    """Samples of an EdgeFeature or AreaFeature on ``mesh`` (both in the same frame)."""
    faces = np.asarray(getattr(feature, "faces", np.zeros(0, int)), dtype=np.int64)
    if faces.size:
        tri = mesh.vertices[mesh.faces[faces]]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
        return FeatureSamples(feature.id, tri.mean(axis=1), area)
    points, weights = [], []
    for line in feature.polylines:
        seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(int(np.ceil(s[-1] / LINE_SPACING_M)), 1) + 1
        t = np.linspace(0.0, s[-1], n)
        points.append(np.stack([np.interp(t, s, line[:, k]) for k in range(3)], axis=1))
        weights.append(np.full(n, s[-1] / n))
    return FeatureSamples(feature.id, np.vstack(points), np.concatenate(weights))


@dataclass
class Coverage:
    feature_id: str
    fraction: float
    covered: np.ndarray  # N bool per sample
    samples: FeatureSamples
    faces: tuple[str, ...] = ()  # the tool faces that pressed the feature, in the order they first did
    pressed_by: np.ndarray | None = None  # N: index into ``faces`` of the first face that pressed each sample (-1: none)

    def as_dict(self) -> dict:
        missed = self.samples.points[~self.covered]
        return {
            "feature": self.feature_id,
            "fraction": self.fraction,
            "samples": int(self.covered.size),
            "missed": int((~self.covered).sum()),
            "first_missed": None if not len(missed) else np.round(missed[0], 4).tolist(),
        }


def _tree(points: np.ndarray) -> cKDTree:
    """A k-d tree over touched points (millions for a whole mould, most of them repeated by
    neighbouring poses), built by sliding midpoints rather than medians: about four times faster
    to build, and a nearest-point query is exact in either tree, so coverage is the same."""
    return cKDTree(points, balanced_tree=False, compact_nodes=False)


def coverage(samples: FeatureSamples, touched: np.ndarray, radius: float = COVERAGE_RADIUS_M) -> Coverage:
    """The weighted share of ``samples`` within ``radius`` of any ``touched`` mould point."""
    touched = np.asarray(touched, dtype=float).reshape(-1, 3)
    if not len(touched):
        covered = np.zeros(len(samples.points), bool)
    else:
        d, _ = _tree(touched).query(samples.points, distance_upper_bound=radius)
        covered = np.isfinite(d)
    total = float(samples.weight.sum())
    fraction = float(samples.weight[covered].sum() / total) if total > 0 else 0.0
    return Coverage(samples.feature_id, fraction, covered, samples)


def first_pressed_by(
    samples: FeatureSamples, touched_by_face: dict[str, np.ndarray], radius: float = COVERAGE_RADIUS_M
) -> tuple[tuple[str, ...], np.ndarray]:
    """(face names, per sample the index of the first of them whose touched points cover it, -1 for
    none): which face pressed which part of a feature that two faces share (a tray's floor: the
    stamp in its middle, the roller round it)."""
    names = tuple(name for name, pts in touched_by_face.items() if len(pts))
    by = np.full(len(samples.points), -1, dtype=np.int64)
    for k, name in enumerate(names):
        d, _ = _tree(np.asarray(touched_by_face[name]).reshape(-1, 3)).query(samples.points, distance_upper_bound=radius)
        by[(by < 0) & np.isfinite(d)] = k
    return names, by
