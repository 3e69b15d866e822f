"""``squeegee``: strokes that push the ply over an outside edge and down its far side.

As a laminator does it: each stroke starts on the adjoining (higher) surface, crosses the edge
and runs down the far side; strokes sit side by side along the edge, overlapping by a set share
of the blade's width, starting in the middle of the edge and alternating outwards so the ply is
smoothed from its centre towards its ends. The blade is pulled at an attack angle (tilted about
its width) and pressed to the asked force. A narrow strip area (too narrow for the stamp, the
selector's choice) is swept the same way: strokes across the strip, side by side along it; a
ring-shaped strip (a tray's wall all round) from its higher border loop down to the other, side
by side round the ring.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from drapecell.api import (
    EdgeFeature,
    Face,
    FeaturePlanner,
    Params,
    PlanContext,
    PlanningError,
    Stroke,
    Workspace,
    deg_to_rad,
    execute_contact,
    feature_problems,
    first_holding,
    hookimpl,
    make_face,
    make_plan,
    mounted_face,
    mounted_problems,
    plan_stroke,
    pressing_depth,
    regulate_depth,
    stations,
    surface_path,
)

PROFILE_STEP_M = 0.002  # spacing of the cross-section points a stroke follows
NORMAL_SMOOTHING_M = 0.008  # the blade turns over a crest within about ± this (a sharp edge has no normal)
RAY_HEIGHT_M = 0.06  # cross-sections are found by casting rays from this far above the edge
APPROACH_M = 0.025  # approach and retract along the normal (short: the strokes are many)
RING_RUN_IN_M = 0.005  # a stroke down a ring's wall starts this far on the surface above it
RING_RUN_OUT_M = 0.004  # and is cast this far past the wall's widest span (then cut at its last face)


class SqueegeeParams(Params):
    feature: str = Field(description="an outside edge (or a narrow strip area) of the mould, e.g. 'edge-1'")
    force_n: float = Field(25.0, gt=0.0, description="pressing force [N], within the tool's limits")
    speed_m_s: float = Field(0.1, gt=0.0, le=0.25, description="TCP speed in contact [m/s]")
    overlap: float = Field(0.25, ge=0.0, lt=0.9, description="share of the blade width neighbouring strokes overlap")
    attack_angle_deg: float = Field(20.0, ge=0.0, le=45.0, description="blade tilt from the surface normal [deg]")
    run_in_m: float = Field(0.02, ge=0.005, le=0.1, description="stroke length on the adjoining surface [m]")
    run_out_m: float = Field(0.02, ge=0.005, le=0.15, description="stroke length down the far side [m]")


def _arc(line: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])


def _at(line: np.ndarray, s_line: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit tangent of a polyline at arc length ``s`` (tangent over ± 5 mm)."""
    p = np.array([np.interp(s, s_line, line[:, k]) for k in range(3)])
    a = np.array([np.interp(max(s - 0.005, 0.0), s_line, line[:, k]) for k in range(3)])
    b = np.array([np.interp(min(s + 0.005, s_line[-1]), s_line, line[:, k]) for k in range(3)])
    t = b - a
    return p, t / np.linalg.norm(t)


def _smooth_normals(normals: np.ndarray, step: float, sigma: float) -> np.ndarray:
    k = np.arange(-int(3 * sigma / step), int(3 * sigma / step) + 1) * step
    w = np.exp(-0.5 * (k / sigma) ** 2)
    padded = np.pad(normals, ((len(k) // 2, len(k) // 2), (0, 0)), mode="edge")
    out = np.stack([np.convolve(padded[:, j], w / w.sum(), mode="valid") for j in range(3)], axis=1)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def cross_section(ws: Workspace, p: np.ndarray, t: np.ndarray, run_in: float, run_out: float, label: str):
    """Surface points and normals across an edge at ``p`` (tangent ``t``), from the higher side
    (``run_in`` before the edge) over it and ``run_out`` down the far side."""
    _, n0 = ws.surface_normals(p[None])
    c = np.cross(t, n0[0])
    c /= np.linalg.norm(c)
    _, ns = ws.surface_normals(np.stack([p + 0.004 * c, p - 0.004 * c]))
    n_e = ns[0] + ns[1]
    n_e -= n_e.dot(t) * t
    n_e /= np.linalg.norm(n_e)
    c = np.cross(t, n_e)
    c /= np.linalg.norm(c)
    _, side = ws.surface_normals(np.stack([p - 0.008 * c, p + 0.008 * c]))
    if side[0][2] < side[1][2]:  # start on the higher (more upward-facing) side: that is -c
        c = -c
    u = np.arange(-run_in, run_out + 1e-9, PROFILE_STEP_M)
    origins = p + u[:, None] * c + RAY_HEIGHT_M * n_e
    hits, faces = ws.mould.cast_down(origins, -n_e)
    ok = faces >= 0
    if not ok[: int(round(run_in / PROFILE_STEP_M)) + 1].all():
        raise PlanningError(f"{label}: the adjoining surface is missing within {run_in * 1000:.0f} mm of the edge", position=tuple(p))
    last = len(ok) if ok.all() else int(np.argmin(ok))
    hits, faces = hits[:last], faces[:last]
    normals = _smooth_normals(ws.mould.face_normals[faces], PROFILE_STEP_M, NORMAL_SMOOTHING_M)
    return hits, normals, n_e


def strip_run(ws: Workspace, area, on_area: np.ndarray, s: float, vs: np.ndarray, width: float, ids: np.ndarray) -> slice | None:
    """Which of the rays of a stroke across a strip (``s`` [m] along it; ``ids``: the faces its
    rays at ``vs`` [m] across it hit, ``on_area[ids]`` whether they are the strip's) the blade runs
    over: from where the strip begins anywhere under the blade's width to where it ends anywhere
    under it. A mesh's border between a strip and a neighbouring feature is jagged (the fillet's
    band takes a facet of the floor here and leaves it to the strip there), so a stroke cut where
    the strip ends under the blade's middle stops short of what the rest of the blade has still to
    press — a feature given to the person beside it kept those facets out of reach of every stroke.
    Past the middle's own stretch of the strip the stroke goes on only over surface joined to it
    (a rim ends it). None when the middle crosses the strip at fewer than two rays."""
    mine = np.flatnonzero(on_area[ids])
    if mine.size < 2:
        return None
    a0, a1, n = area.axes[0], area.axes[1], area.normal
    across = np.linspace(-width / 2, width / 2, max(int(np.ceil(width / PROFILE_STEP_M)), 1) + 1)
    origins = area.centroid + (s + across)[:, None, None] * a0 + vs[None, :, None] * a1 + RAY_HEIGHT_M * n
    _, under = ws.mould.cast_down(origins.reshape(-1, 3), -n)
    on = np.flatnonzero(on_area[under].reshape(len(across), len(vs)).any(axis=0))
    first, last = int(mine[0]), int(mine[-1])
    while first > on[0] and ids[first - 1] >= 0:
        first -= 1
    while last < on[-1] and ids[last + 1] >= 0:
        last += 1
    return slice(first, last + 1)


def strip_lines(ws: Workspace, area, width: float, overlap: float, label: str):
    """Cross-strip lines of a narrow area: (points, normals) per stroke, from its higher side down,
    side by side along its long axis, middle first; each as long as the strip reaches under the
    blade's whole width (:func:`strip_run`)."""
    samples = ws.samples(area)
    a0, a1, n = area.axes[0], area.axes[1], area.normal
    rel = samples.points - area.centroid
    u, v = rel @ a0, rel @ a1
    faces = np.zeros(ws.ctx.mould.mesh.n_faces + 1, dtype=bool)  # (the last entry: a ray that hits nothing)
    faces[np.asarray(area.faces)] = True
    vs = np.arange(v.min() - 0.004, v.max() + 0.004 + 1e-9, PROFILE_STEP_M)
    lines = []
    for s in stations(u.max() - u.min(), width, overlap) + u.min():
        origins = area.centroid + s * a0 + vs[:, None] * a1 + RAY_HEIGHT_M * n
        hits, ids = ws.mould.cast_down(origins, -n)
        run = strip_run(ws, area, faces, s, vs, width, ids)
        if run is None:
            continue
        hits, ids = hits[run], ids[run]
        if np.any(ids < 0):
            raise PlanningError(f"{label}: the strip has a hole at {s:.3f} m along it", position=tuple(origins[0]))
        normals = _smooth_normals(ws.mould.face_normals[ids], PROFILE_STEP_M, NORMAL_SMOOTHING_M)
        if hits[0][2] < hits[-1][2]:
            hits, normals = hits[::-1], normals[::-1]
        lines.append((hits, normals))
    return lines


def ring_lines(ws: Workspace, area, loops: list[np.ndarray], width: float, overlap: float, label: str):
    """Strokes down a ring-shaped strip (a tray's wall all round): from its higher border loop
    across the strip to its other border, side by side round the ring, as a laminator works a
    wall from its top edge down. (points, normals) per stroke, in ``stations`` order."""
    vertices = ws.ctx.mould.mesh.vertices
    heights = [float(np.mean(vertices[l] @ area.normal)) for l in loops[:2]]
    top, bottom = (vertices[loops[0]], vertices[loops[1]]) if heights[0] >= heights[1] else (vertices[loops[1]], vertices[loops[0]])
    top = np.vstack([top, top[:1]])
    across = float(cKDTree(bottom).query(top)[0].max())  # the strip's widest span, border to border
    faces = set(np.asarray(area.faces).tolist())
    s_top = _arc(top)
    lines = []
    for s in stations(s_top[-1], width, overlap, closed=True):
        p, t = _at(top, s_top, s)
        points, normals, _ = cross_section(ws, p, t, RING_RUN_IN_M, across + RING_RUN_OUT_M, label)
        ids = ws.mould.query(points)[2]
        on = np.flatnonzero([i in faces for i in ids])
        if len(on) < 2:
            continue
        lines.append((points[: on[-1] + 1], normals[: on[-1] + 1]))
    return lines


def is_ring(ws: Workspace, area) -> list[np.ndarray] | None:
    """The border loops of an area when it is a ring (two or more long loops), else None."""
    from drapecell.api import boundary_loops

    mesh = ws.ctx.mould.mesh
    loops = boundary_loops(mesh.faces[np.asarray(area.faces)], len(mesh.vertices))
    long = [l for l in loops if len(l) >= 8]
    return long if len(long) >= 2 else None


def plan_line(ws: Workspace, face: Face, points, normals, q_now, *, feature_id, label, force_n, speed, tilts) -> Stroke:
    """One blade stroke along ``points``: depth from the force, the first tilt whose motion is clear.

    The blade is symmetric about its width, so it may also be held turned half round about the
    normal (the same stroke, the holder on the other side): on a combined tool that swings the
    other faces to the other side, which often clears a wall they would otherwise touch."""

    def attempt(yaw: float, tilt: float, branches: int = 1) -> Stroke:
        flat = surface_path(points, normals, yaw_rad=yaw, tilt_rad=tilt, clearance=APPROACH_M, spacing=0.001)
        depth = pressing_depth(ws, face, flat, force_n, label)
        path = regulate_depth(ws, face, flat, depth, force_n)
        return plan_stroke(ws, face, path, q_now, feature_id=feature_id, label=label, depth_m=depth, contact_speed=speed, branches=branches)

    return first_holding(
        attempt,
        [(yaw, tilt) for yaw in (0.0, np.pi) for tilt in tilts],
        lambda yaw, tilt: f"tilt {np.degrees(tilt):+.0f}°{' turned' if yaw else ''}",
    )


def plan_feature(ws: Workspace, face: Face, feature, params: SqueegeeParams, q_now: np.ndarray, skill: str = "squeegee") -> list[Stroke]:
    """All strokes of the squeegee on one outside edge or strip area, from ``q_now``."""
    attack = deg_to_rad(params.attack_angle_deg)
    tilts = [attack, -attack, attack / 2, -attack / 2, 0.0] if attack > 0 else [0.0]
    width = face.spec.blade_width_m
    strokes: list[Stroke] = []
    q = q_now
    if isinstance(feature, EdgeFeature):
        if feature.kind != "outside":
            raise PlanningError(f"{skill}: {feature.id} is an inside edge; the squeegee drapes outside edges (use the roller)")
        todo = []
        for line in feature.polylines:
            s_line = _arc(line)
            closed = np.linalg.norm(line[0] - line[-1]) < 0.01 and s_line[-1] > 4 * width
            for s in stations(s_line[-1], width, params.overlap, closed):
                todo.append((line, s_line, s))
        for k, (line, s_line, s) in enumerate(todo):
            label = f"{skill}: {feature.id} stroke {k + 1}/{len(todo)}"
            p, t = _at(line, s_line, s)
            points, normals, _ = cross_section(ws, p, t, params.run_in_m, params.run_out_m, label)
            stroke = plan_line(
                ws,
                face,
                points,
                normals,
                q,
                feature_id=feature.id,
                label=label,
                force_n=params.force_n,
                speed=params.speed_m_s,
                tilts=tilts,
            )
            strokes.append(stroke)
            q = stroke.trajectory.q[-1]
        return strokes
    loops = is_ring(ws, feature)
    lines = (
        ring_lines(ws, feature, loops, width, params.overlap, f"{skill}: {feature.id}")
        if loops
        else strip_lines(ws, feature, width, params.overlap, f"{skill}: {feature.id}")
    )
    if not lines:
        raise PlanningError(f"{skill}: no stroke line lies on area {feature.id}")
    for k, (points, normals) in enumerate(lines):
        label = f"{skill}: {feature.id} stroke {k + 1}/{len(lines)}"
        stroke = plan_line(
            ws, face, points, normals, q, feature_id=feature.id, label=label, force_n=params.force_n, speed=params.speed_m_s, tilts=tilts
        )
        strokes.append(stroke)
        q = stroke.trajectory.q[-1]
    return strokes


class SqueegeeSkill:
    name: ClassVar[str] = "squeegee"
    Params: ClassVar[type[SqueegeeParams]] = SqueegeeParams

    def check(self, params: SqueegeeParams, ctx) -> list:
        return mounted_problems(ctx, ("squeegee",), self.name) + feature_problems(ctx, [params.feature], ("feature",), self.name)

    def plan(self, ctx: PlanContext, params: SqueegeeParams):
        ws = Workspace.of(ctx, self.name)
        tool, spec = mounted_face(ctx, "squeegee", self.name)
        feature = ws.feature(params.feature, self.name)
        face = make_face(ctx, tool, spec)
        strokes = plan_feature(ws, face, feature, params, ctx.q_start, self.name)
        return make_plan(
            self.name,
            ws,
            strokes,
            {feature.id: ws.samples(feature)},
            f"{len(strokes)} strokes on {feature.id} with {spec.name} at {params.force_n:.0f} N",
        )

    def execute(self, plan, cell, control):
        return execute_contact(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list:
    return [SqueegeeSkill()]


def _plan_for_auto_drape(
    ws: Workspace, face: Face, feature, q_now: np.ndarray, *, force_n: float, skill: str, skipped: list[str] | None = None
) -> list[Stroke]:
    return plan_feature(ws, face, feature, SqueegeeParams(feature=feature.id, force_n=force_n), q_now, skill)


@hookimpl
def drapecell_register_feature_planners() -> list:
    # outside edges; a strip too narrow for the stamp is swept flat with the blade
    return [FeaturePlanner("squeegee", ("outside", "flat", "single_curved"), _plan_for_auto_drape, default_force_n=25.0)]
