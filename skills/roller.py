"""``roller``: the silicone roller pressed into an inside edge's fillet, run along the edge.

The roller's axis lies along the edge (TCP y, yaw π/2) and its cylinder sits in the fillet. A
roller of radius r touches a fillet of radius R ≥ r over the arc where the gap between the two
circles, (R - r)(1 - cos φ), stays within the pressing tolerance; a wide fillet therefore gets
several passes side by side across it, each pressed along the fillet's normal there. A fillet
smaller than the roller (or a sharp inside edge) cannot be reached: planning refuses it.
Closed edges (a tray's inner corner) are run in overlapping segments so the wrist never winds.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from pydantic import Field

from drapecell.core.errors import PlanningError
from drapecell.core.geometry.features import EdgeFeature
from drapecell.core.hookspecs import hookimpl
from drapecell.core.limits import PRESSING_TOLERANCE_M
from drapecell.core.motion.surface_path import surface_path
from drapecell.core.skill import Params, PlanContext

from ._contact import (Face, Stroke, Workspace, execute_contact, make_face, make_plan, mounted_face, plan_stroke,
                       pressing_depth, regulate_depth)

SEGMENT_M = 0.3  # longest single pass; closed or longer edges are run in overlapping segments
LINE_STEP_M = 0.004
APPROACH_M = 0.03
TILTS_RAD = (0.0, 0.35, -0.35, 0.7, -0.7)  # turns about the roller's own axis, tried in order (the combined tool's other faces must clear)


class RollerParams(Params):
    feature: str = Field(description="an inside edge of the mould, e.g. 'edge-0'")
    force_n: float = Field(25.0, gt=0.0, description="pressing force [N], within the tool's limits")
    speed_m_s: float = Field(0.1, gt=0.0, le=0.25, description="TCP speed in contact [m/s]")
    overlap: float = Field(0.2, ge=0.0, lt=0.9, description="share of a pass's pressed arc neighbouring passes overlap")


def pass_angles(fillet_radius: float, roller_radius: float, bend_rad: float, overlap: float,
                tolerance: float = PRESSING_TOLERANCE_M) -> np.ndarray:
    """Angles (about the edge, from the fillet's middle) of the passes that press the whole fillet arc."""
    gap = fillet_radius - roller_radius
    half_cover = math.pi if gap <= tolerance else math.acos(1.0 - tolerance / gap)
    half_band = bend_rad / 2
    if half_cover >= half_band:
        return np.array([0.0])
    reach = half_band - half_cover
    n = int(math.ceil(2 * reach / (2 * half_cover * (1.0 - overlap)) - 1e-9)) + 1
    angles = np.linspace(-reach, reach, n)
    return angles[np.argsort(np.abs(angles), kind="stable")]


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of rows of ``v`` about rows of unit ``axis`` by ``angle``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.einsum("ij,ij->i", axis, v)[:, None] * (1 - c)


def segments(line: np.ndarray) -> list[np.ndarray]:
    """The polyline resampled every LINE_STEP_M and cut into overlapping pieces of at most SEGMENT_M."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    n = max(int(math.ceil(s[-1] / LINE_STEP_M)), 1) + 1
    t = np.linspace(0.0, s[-1], n)
    pts = np.stack([np.interp(t, s, line[:, k]) for k in range(3)], axis=1)
    if s[-1] <= SEGMENT_M:
        return [pts]
    pieces = int(math.ceil(s[-1] / SEGMENT_M))
    bounds = np.linspace(0.0, s[-1], pieces + 1)
    overlap = 0.02
    return [pts[(t >= max(a - overlap, 0.0)) & (t <= min(b + overlap, s[-1]))] for a, b in zip(bounds[:-1], bounds[1:])]


def about_axis(untilted, tilted, radius: float):
    """``tilted`` moved so that each pose's roller axis (radius above the TCP) is where ``untilted`` has it:
    a turn about the roller's own axis leaves its contact in the fillet unchanged."""
    from drapecell.core.motion.surface_path import ToolPath

    up = np.array([0.0, 0.0, -radius])
    T = tilted.T.copy()
    T[:, :3, 3] += untilted.T[:, :3, :3] @ up - tilted.T[:, :3, :3] @ up
    p = T[:, :3, 3]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return ToolPath(T, s, tilted.stops.copy(), tilted.kind.copy())


def plan_feature(ws: Workspace, face: Face, feature, params: RollerParams, q_now: np.ndarray,
                 skill: str = "roller") -> list[Stroke]:
    """All passes of the roller in one inside edge's fillet."""
    if not isinstance(feature, EdgeFeature) or feature.kind != "inside":
        raise PlanningError(f"{skill}: {feature.id} is not an inside edge; the roller drapes inside edges")
    r = face.spec.radius_m
    if feature.sharp:
        raise PlanningError(f"{skill}: inside edge {feature.id} is sharp (no fillet above {feature.resolution_m * 1000:.1f} mm "
                            f"resolved); the {r * 1000:.1f} mm roller cannot reach its bottom")
    if feature.radius_m < r:
        raise PlanningError(f"{skill}: the fillet of {feature.id} has radius {feature.radius_m * 1000:.1f} mm, smaller than "
                            f"the roller's {r * 1000:.1f} mm; the roller cannot press into its bottom")
    angles = pass_angles(feature.radius_m, r, feature.bend_angle_rad, params.overlap)
    strokes: list[Stroke] = []
    q = q_now
    todo = [(seg, a) for line in feature.polylines for seg in segments(line) for a in angles]
    for k, (seg, angle) in enumerate(todo):
        label = f"{skill}: {feature.id} pass {k + 1}/{len(todo)}"
        closed = np.linalg.norm(seg[0] - seg[-1]) < 0.01
        if not closed and len(seg) > 6:
            seg = seg[2:-2]  # a mould's border bends the normals; the roller's width still covers the ends
        surface, normals = ws.surface_normals(seg)
        tangent = np.gradient(surface, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        kernel = np.ones(9) / 9
        normals = np.stack([np.convolve(np.pad(normals[:, j], 4, mode="edge"), kernel, mode="valid") for j in range(3)], axis=1)
        normals -= np.einsum("ij,ij->i", normals, tangent)[:, None] * tangent
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        centre = surface + feature.radius_m * normals  # the fillet's axis
        n_k = _rotate(normals, tangent, np.full(len(seg), angle))
        points = centre - feature.radius_m * n_k
        errors = []
        for tilt in TILTS_RAD:
            try:
                flat = about_axis(surface_path(points, n_k, yaw_rad=math.pi / 2, clearance=APPROACH_M),
                                  surface_path(points, n_k, yaw_rad=math.pi / 2, tilt_rad=tilt, clearance=APPROACH_M), r)
                depth = pressing_depth(ws, face, flat, params.force_n, label)
                path = regulate_depth(ws, face, flat, depth, params.force_n)
                stroke = plan_stroke(ws, face, path, q, feature_id=feature.id, label=label, depth_m=depth,
                                     contact_speed=params.speed_m_s)
                break
            except PlanningError as exc:
                errors.append(f"tilt {math.degrees(tilt):+.0f}°: {exc}")
        else:
            raise PlanningError("; ".join(errors))
        strokes.append(stroke)
        q = stroke.trajectory.q[-1]
    return strokes


class RollerSkill:
    name: ClassVar[str] = "roller"
    Params: ClassVar[type[RollerParams]] = RollerParams

    def plan(self, ctx: PlanContext, params: RollerParams):
        ws = Workspace.of(ctx, self.name)
        tool, spec = mounted_face(ctx, "roller", self.name)
        feature = ws.feature(params.feature, self.name)
        face = make_face(ctx, tool, spec)
        strokes = plan_feature(ws, face, feature, params, ctx.q_start, self.name)
        return make_plan(self.name, ws, strokes, {feature.id: ws.samples(feature)},
                         f"{len(strokes)} passes in {feature.id} with {spec.name} at {params.force_n:.0f} N")

    def execute(self, plan, cell, control):
        return execute_contact(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list:
    return [RollerSkill()]
