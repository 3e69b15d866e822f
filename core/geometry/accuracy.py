"""Scoring extracted features against a mould's construction-known truth.

Used by the tests and by anyone checking extraction on a new mould with known features: how much
true edge length was found with the right kind, how much found edge length is not on any true
edge, and how each true area's size and kind compare with the area found at its point.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .features import Features

FAMILY = {"flat": "flat_or_single_curved", "single_curved": "flat_or_single_curved", "double_curved": "double_curved"}


@dataclass
class Score:
    true_edge_length_m: float
    found_fraction: float  # of true edge length, found with the right kind
    false_length_m: float  # found edge length farther than the tolerance from every true edge
    areas: list[dict] = field(default_factory=list)  # per true area: true, found, relative error, kinds

    @property
    def worst_area_error(self) -> float:
        return max((abs(a["relative_error"]) for a in self.areas), default=0.0)

    @property
    def area_kinds_match(self) -> bool:
        return all(FAMILY[a["true_kind"]] == FAMILY.get(a["found_kind"], "none") for a in self.areas)


def _densify(line: np.ndarray, spacing: float) -> np.ndarray:
    line = np.asarray(line, dtype=float)
    if len(line) < 2:
        return line
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    q = np.linspace(0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    return np.stack([np.interp(q, s, line[:, k]) for k in range(3)], axis=1)


def score(features: Features, truth: dict, mesh_vertices: np.ndarray, mesh_faces: np.ndarray, tol_m: float = 0.006) -> Score:
    """Compare ``features`` with ``truth`` (the ``.truth.json`` of an example mould)."""
    spacing = 0.001
    true_pts, true_kind, true_tol = [], [], []
    for e in truth["edges"]:
        line = np.asarray(e["polyline"])
        if e.get("closed"):
            line = np.vstack([line, line[:1]])
        p = _densify(line, spacing)
        true_pts.append(p)
        true_kind += [e["kind"]] * len(p)
        # a line anywhere on the fillet is on the edge: allow half the fillet's chord width
        chord = 4.0 * e["radius_m"] * np.sin(np.radians(e["bend_angle_deg"]) / 4.0)
        true_tol += [max(tol_m, 0.5 * chord + 0.002)] * len(p)
    found_pts, found_kind = [], []
    for e in features.edges:
        for line in e.polylines:
            p = _densify(line, spacing)
            found_pts.append(p)
            found_kind += [e.kind] * len(p)
    true_len = float(sum(e["length_m"] for e in truth["edges"]))
    if true_pts:
        tp = np.vstack(true_pts)
        tk = np.array(true_kind)
        tt = np.array(true_tol)
    else:
        tp, tk = np.zeros((0, 3)), np.array([])
    if found_pts:
        fp = np.vstack(found_pts)
        fk = np.array(found_kind)
    else:
        fp, fk = np.zeros((0, 3)), np.array([])
    found_frac = 1.0
    if len(tp):
        hit = np.zeros(len(tp), dtype=bool)
        for kind in ("outside", "inside"):
            t_sel, f_sel = tk == kind, fk == kind
            if t_sel.any() and f_sel.any():
                d, _ = cKDTree(fp[f_sel]).query(tp[t_sel])
                hit[np.flatnonzero(t_sel)[d <= tt[t_sel]]] = True
        found_frac = float(hit.mean())
    false_len = 0.0
    if len(fp):
        if len(tp):
            d, nearest = cKDTree(tp).query(fp)
            false_len = float((d > tt[nearest]).sum() * spacing)
        else:
            false_len = float(len(fp) * spacing)
    # areas: the found area holding the face nearest to the true area's point
    centroids = mesh_vertices[mesh_faces].mean(axis=1)
    tree = cKDTree(centroids)
    label_area = {len(features.edges) + i: a for i, a in enumerate(features.areas)}
    rows = []
    for a in truth["areas"]:
        _, face = tree.query(np.asarray(a["point"]))
        found = label_area.get(int(features.face_label[face]))
        found_area = found.area_m2 if found else 0.0
        rows.append(
            {
                "true_kind": a["kind"],
                "found_kind": found.kind if found else "none",
                "true_m2": a["area_m2"],
                "found_m2": found_area,
                "relative_error": (found_area - a["area_m2"]) / a["area_m2"],
            }
        )
    return Score(true_len, found_frac, false_len, rows)
