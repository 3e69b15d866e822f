"""The spatula's feature planner: one stroke along each line of a sharp inside corner.

The blade is held edge-on (its width along the corner line, yaw a quarter turn from "x along
the stroke") and pressed along the corner's bisector, the mean normal of the two walls there, so
its rounded tip bears on both walls at once. The depth that gives the asked force comes from the
contact model; the stroke is checked for reach, tool-body collision and force by ``plan_stroke``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from drapecell.api import EdgeFeature, Face, PlanningError, Stroke, Workspace, first_holding, plan_stroke, pressing_depth, surface_path

STEP_M = 0.002  # spacing of the corner points the stroke follows
WALL_REACH_M = 0.006  # mesh faces this close to a corner point give its walls' mean normal
APPROACH_M = 0.03
SPEED_M_S = 0.05  # slow: the tip tucks the ply in as it goes
NORMAL_SMOOTHING_M = 0.01  # the bisector is averaged over about ± this along the line (a mesh polyline wobbles)
PATH_SMOOTHING_M = 0.0003  # RMS the path may miss the corner points by, to smooth the polyline's facet noise
TILTS_RAD = (0.0, math.radians(15.0), math.radians(-15.0))
YAWS_RAD = (math.pi / 2, -math.pi / 2)


def corner_points(line: np.ndarray) -> np.ndarray:
    """The corner line resampled every STEP_M (ends kept)."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / STEP_M)), 1) + 1)
    return np.stack([np.interp(t, s, line[:, k]) for k in range(3)], axis=1)


def bisector_normals(ws: Workspace, points: np.ndarray) -> np.ndarray:
    """At each corner point, the area-weighted mean normal of the mesh faces within WALL_REACH_M:
    the two walls' normals averaged, i.e. the bisector a spatula presses along."""
    mesh = ws.ctx.mould.mesh
    tri = mesh.vertices[mesh.faces]
    centroids = tri.mean(axis=1)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    tree = cKDTree(centroids)
    out = np.zeros_like(points)
    for k, p in enumerate(points):
        near = tree.query_ball_point(p, WALL_REACH_M)
        if not near:
            raise PlanningError(f"no mould surface within {WALL_REACH_M * 1000:.0f} mm of the corner point {np.round(p, 4).tolist()}")
        n = (ws.mould.face_normals[near] * area[near, None]).sum(axis=0)
        out[k] = n / np.linalg.norm(n)
    half = max(int(round(NORMAL_SMOOTHING_M / STEP_M)), 1)
    kernel = np.exp(-0.5 * (np.arange(-half, half + 1) / (half / 2)) ** 2)
    padded = np.pad(out, ((half, half), (0, 0)), mode="edge")
    smooth = np.stack([np.convolve(padded[:, k], kernel / kernel.sum(), mode="valid") for k in range(3)], axis=1)
    return smooth / np.linalg.norm(smooth, axis=1, keepdims=True)


def plan_corner(
    ws: Workspace, face: Face, feature, q_now: np.ndarray, *, force_n: float, skill: str, skipped: list[str] | None = None
) -> list[Stroke]:
    """A stroke per line of a sharp inside edge, from ``q_now``; PlanningError when one cannot be planned."""
    if not isinstance(feature, EdgeFeature) or feature.kind != "inside":
        raise PlanningError(f"{skill}: {feature.id} is not an inside edge; the spatula drapes inside corners")
    strokes: list[Stroke] = []
    q = q_now
    for k, line in enumerate(feature.polylines):
        label = f"{skill}: {feature.id} stroke {k + 1}/{len(feature.polylines)}"
        points = corner_points(np.asarray(line, dtype=float))
        normals = bisector_normals(ws, points)

        def attempt(tilt: float, yaw: float, branches: int = 1) -> Stroke:
            shape = {"yaw_rad": yaw, "tilt_rad": tilt, "clearance": APPROACH_M, "smoothing": PATH_SMOOTHING_M}
            at_surface = surface_path(points, normals, **shape)
            depth = pressing_depth(ws, face, at_surface, force_n, label)
            path = surface_path(points, normals, depth=depth, **shape)
            return plan_stroke(
                ws, face, path, q, feature_id=feature.id, label=label, depth_m=depth, contact_speed=SPEED_M_S, branches=branches
            )

        holdings = [(tilt, yaw) for yaw in YAWS_RAD for tilt in TILTS_RAD]
        stroke = first_holding(attempt, holdings, lambda tilt, yaw: f"tilt {math.degrees(tilt):.0f}°, yaw {math.degrees(yaw):.0f}°")
        strokes.append(stroke)
        q = stroke.trajectory.q[-1]
    return strokes
