"""Centre lines of edge bands: a band of mesh vertices traced into one or more polylines.

Tracing walks along the band, re-centring on the mean of the band points near each step, so the
line runs down the middle of a fillet whatever the triangulation; a branch or a gap starts a new
polyline. The walk is a loop over steps along the line (hundreds), never over triangles.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from .neighbours import ball_pairs


def trace_polylines(points: np.ndarray, step: float, radius: float, max_lines: int = 16) -> list[np.ndarray]:
    """Polylines (each (n, 3), closed loops repeat their first point at the end) through ``points``."""
    if len(points) < 2:
        return []
    tree = cKDTree(points)
    covered = np.zeros(len(points), dtype=bool)
    lines: list[np.ndarray] = []
    for _ in range(max_lines):
        left = np.flatnonzero(~covered)
        if len(left) < 3:
            break
        seed = left[0]
        start = _centre(points, tree, points[seed], radius)
        idx = tree.query_ball_point(start, radius)
        t = _principal(points[idx])
        forward, closed = _walk(points, tree, start, t, step, radius, covered)
        if closed:
            line = np.vstack([start, forward, start])
        else:
            backward, _ = _walk(points, tree, start, -t, step, radius, covered)
            line = np.vstack([backward[::-1], start, forward])
        hit = ball_union(tree, line, radius * 1.5)
        newly = hit[~covered[hit]]
        covered[hit] = True
        if len(newly) < 3:
            break
        if polyline_length(line) > 2 * radius or (not lines and polyline_length(line) > 0):
            lines.append(line)
    return lines


def ball_union(tree: cKDTree, centres: np.ndarray, radius: float) -> np.ndarray:
    """Sorted indices of the tree's points within ``radius`` [m] of any of ``centres``."""
    _, flat = ball_pairs(tree, centres, radius, return_sorted=False)
    hit = np.zeros(tree.n, dtype=bool)
    hit[flat] = True
    return np.flatnonzero(hit)


def _centre(points: np.ndarray, tree: cKDTree, q: np.ndarray, radius: float) -> np.ndarray:
    idx = tree.query_ball_point(q, radius)
    return points[idx].mean(axis=0) if idx else q


def _principal(pts: np.ndarray) -> np.ndarray:
    if len(pts) < 2:
        return np.array([1.0, 0.0, 0.0])
    c = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    return vt[0]


def _walk(points, tree, start, t, step, radius, covered, max_steps: int = 100000) -> tuple[np.ndarray, bool]:
    """Steps from ``start`` along ``t``; returns the points after the start, and whether the walk
    came back to the start (a loop). A walk that only meets points it has already passed ends."""
    out = []
    p = start
    travelled = 0.0
    seen = covered.copy()  # points of earlier lines count as passed, so no line is traced twice
    seen[tree.query_ball_point(start, radius)] = True
    stale = 0
    # one step is a ball query and a mean over it: the arrays are indexed once a step and 3-vector
    # lengths taken as square roots of dot products (a walk is hundreds of steps, each step a
    # few microseconds of numpy calls)
    for _ in range(max_steps):
        q = p + step * t
        idx = np.asarray(tree.query_ball_point(q, radius), dtype=np.intp)
        if len(idx) < 2:
            break
        was = seen[idx]
        fresh = not was.all()
        seen[idx] = True
        p_new = points[idx].mean(axis=0)
        move = p_new - p
        adv = float(move @ t)
        if adv < 0.25 * step:
            break
        # back at the start (a loop): the walk may run beside its first pass within the band
        if travelled > 4 * radius:
            back = p_new - start
            if math.sqrt(float(back @ back)) < 2 * radius:
                return np.array(out).reshape(-1, 3), True
        stale = 0 if fresh else stale + 1
        if stale >= 3:
            break
        t = move / math.sqrt(float(move @ move))
        p = p_new
        travelled += adv
        out.append(p)
    # the band goes on past the last centre by up to the ball radius: extend to its far end
    idx = tree.query_ball_point(p, radius)
    if idx and not (stale >= 3):
        ahead = float(((points[idx] - p) @ t).max())
        if ahead > 0.1 * step:
            out.append(p + ahead * t)
    if stale >= 3:
        out = out[: max(len(out) - 2, 0)]
    return np.array(out).reshape(-1, 3), False


def polyline_length(line: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) if len(line) > 1 else 0.0


def course_sag(line: np.ndarray, chord: float) -> float:
    """How far a straight tool ``chord`` long, laid along the line, leaves it at its middle [m]
    (the line is smoothed over half the chord first, so tracing wobble does not count)."""
    if len(line) < 3:
        return 0.0
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(seg)]
    if s[-1] < chord:
        return 0.0
    step = chord / 8
    q = np.arange(0.0, s[-1] + 1e-12, step)
    pts = _at(line, s, q)
    k = 4  # moving average over half the chord
    if len(pts) > 2 * k + 1:
        kernel = np.ones(k + 1) / (k + 1)
        pts = np.stack([np.convolve(np.pad(pts[:, j], (k // 2, k // 2), mode="edge"), kernel, mode="valid") for j in range(3)], axis=1)
    n = int(round(chord / step))
    if len(pts) <= n:
        return 0.0
    a, m, b = pts[:-n], pts[n // 2 : len(pts) - n + n // 2], pts[n:]
    return float(np.linalg.norm(m - 0.5 * (a + b), axis=1).max())


def min_turn_radius(line: np.ndarray, window: float) -> float:
    """The radius a circle would need to give the line's worst sag over chords of ``window``:
    r = window² / (8 sag) [m]; inf for a straight line."""
    sag = course_sag(line, window)
    return float("inf") if sag <= 1e-6 * window else window * window / (8.0 * sag)


def _at(line: np.ndarray, s: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(q, s, line[:, k]) for k in range(3)], axis=1)
