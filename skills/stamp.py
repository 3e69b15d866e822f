"""``stamp``: the silicone stamp's roll-off over an area, tiled with overlap until it is covered.

One tile: the stamp touches down along one end of its curved face (tilted so that end is lowest),
rolls about the contact line while translating — without slipping, so the contact advances on
the surface exactly as far as on the face — and lifts off at the other end. The contact line runs
along the surface (found by casting rays onto it), so a single-curved area is rolled as well as
a flat one. Motion is planned for a TCP on the roll axis (the face's centre of curvature): that
point moves smoothly, while the face centre would stop dead at mid-roll (a cycloid's cusp).
A flat area's tiles come from a greedy cover in its plane that follows its borders
(``drapecell.core.contact.stamp_tiles``); a single-curved one's are laid in rows. Either way they are pressed from the
area's centre outwards.
"""

from __future__ import annotations

import itertools
import math
from typing import ClassVar

import numpy as np
from pydantic import Field

from drapecell.api import (
    APPROACH,
    CONTACT,
    RETRACT,
    AreaFeature,
    Face,
    FeatureSamples,
    FeaturePlanner,
    Params,
    PlanContext,
    PlanningError,
    Stroke,
    ToolPath,
    Workspace,
    analytic_solutions,
    coverage,
    execute_contact,
    feature_problems,
    first_holding,
    hookimpl,
    make_face,
    make_plan,
    map_units,
    mounted_face,
    mounted_problems,
    plan_stroke,
    planned_touch,
    pressing_depth,
    progress,
    relink,
    shared,
    sharing,
    stations,
)
from drapecell.api import stamp_tiles as _stamp_tiles

ROLL_SHARE = 0.9  # of the face's arc that rolls on the surface (the rest keeps the contact off the face's rim)
STEP_M = 0.002
RAY_HEIGHT_M = 0.08
APPROACH_M = 0.03
TILES_PER_PIECE = 8  # tiles planned one after another as one piece; pieces are planned apart and joined
MAX_TOUCH_UPS = 40  # tiles added for what the laid tiles miss (a corner, a sliver): more means the layout is wrong
TOUCH_UP_OPTIONS = 5  # tiles tried in turn for a spot a touch-up was laid for (the first is the touch-up itself)
MAX_OTHER_TOUCH_UPS = 12  # tiles tried in all for the spots of failed touch-ups: where more fail, the tool cannot reach


class StampParams(Params):
    feature: str = Field(description="a flat or single-curved area of the mould, e.g. 'area-0'")
    force_n: float = Field(40.0, gt=0.0, description="pressing force [N], within the tool's limits")
    speed_m_s: float = Field(0.05, gt=0.0, le=0.25, description="speed of the roll axis in contact [m/s]")
    overlap: float = Field(0.15, ge=0.0, lt=0.9, description="share of a tile neighbouring tiles overlap")


def rolloff_poses(spec, points: np.ndarray, normals: np.ndarray, depth: float) -> np.ndarray:
    """Roll-axis poses (K × 4 × 4) rolling the face along surface ``points`` (arc-length spaced, centred).

    At contact arc u (from the line's middle) the face point at arc u touches the surface, tilted by
    a = u / R about the roll axis; the axis sits R above the pressed contact point, along the normal.
    """
    R = spec.rolloff_radius_m
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
    u = s - s[-1] / 2
    t = np.gradient(points, axis=0)
    z = -normals
    x = t - np.einsum("ij,ij->i", t, z)[:, None] * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    R_surf = np.stack([x, y, z], axis=2)
    a = u / R
    ca, sa = np.cos(-a), np.sin(-a)
    R_y = np.zeros((len(a), 3, 3))
    R_y[:, 0, 0], R_y[:, 0, 2], R_y[:, 1, 1], R_y[:, 2, 0], R_y[:, 2, 2] = ca, sa, 1.0, -sa, ca
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, :3, :3] = R_surf @ R_y
    T[:, :3, 3] = points - depth * normals + R * normals
    return T


def tile_path(poses: np.ndarray, normals: np.ndarray, clearance: float = APPROACH_M) -> ToolPath:
    """Approach along the first normal, the roll, retract along the last normal."""

    def straight(T, n, outward):
        k = max(int(math.ceil(clearance / STEP_M)), 1)
        f = np.linspace(1.0, 0.0, k + 1)[:-1] if not outward else np.linspace(0.0, 1.0, k + 1)[1:]
        out = np.repeat(T[None], len(f), axis=0)
        out[:, :3, 3] = T[:3, 3] + f[:, None] * clearance * n
        return out

    a = straight(poses[0], normals[0], False)
    r = straight(poses[-1], normals[-1], True)
    T = np.concatenate([a, poses, r])
    kind = np.concatenate([np.full(len(a), APPROACH), np.full(len(poses), CONTACT), np.full(len(r), RETRACT)])
    p = T[:, :3, 3]
    s = np.concatenate([[0.0], np.cumsum(np.maximum(np.linalg.norm(np.diff(p, axis=0), axis=1), 1e-9))])
    return ToolPath(T, s, np.array([0, len(a), len(a) + len(poses) - 1, len(T) - 1]), kind)


def tiles(ws: Workspace, face: Face, area: AreaFeature, overlap: float):
    """(roll direction, centre (u, v) in the area's plane) of every tile, centre first, and the roll half-length."""
    spec = face.spec
    half_roll = ROLL_SHARE * spec.length_m / 2
    samples = ws.samples(area).points - area.centroid
    best = None
    for roll, across in ((area.axes[0], area.axes[1]), (area.axes[1], area.axes[0])):
        u, v = samples @ roll, samples @ across
        us = stations(u.max() - u.min(), 2 * half_roll, overlap) + u.min()
        vs = stations(v.max() - v.min(), spec.width_m, overlap) + v.min()
        if best is None or len(us) * len(vs) < len(best[1]) * len(best[2]):
            best = (roll, across, us, vs)
    roll, across, us, vs = best
    centres = sorted(((a, b) for a in us for b in vs), key=lambda c: math.hypot(*c))
    return roll, across, centres, half_roll


def roll_line(ws: Workspace, area: AreaFeature, roll, centre3, half_roll: float):
    """Surface points and normals under a tile's roll line (through ``centre3`` along ``roll``), or
    None when it leaves the area."""
    u = np.arange(-half_roll, half_roll + 1e-9, STEP_M)
    origins = centre3 + u[:, None] * roll + RAY_HEIGHT_M * area.normal
    hits, ids = ws.mould.cast_down(origins, -area.normal)
    faces = set(np.asarray(area.faces).tolist())
    if np.any(ids < 0) or not all(i in faces for i in ids):
        return None
    if area.kind == "flat":  # one plane: its fitted normal, not the facets' (which tilt where it meets a fillet)
        return hits, np.repeat(area.normal[None], len(hits), axis=0)
    normals = ws.mould.face_normals[ids]
    kernel = np.ones(9) / 9
    normals = np.stack([np.convolve(np.pad(normals[:, j], 4, mode="edge"), kernel, mode="valid") for j in range(3)], axis=1)
    return hits, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def tile_lines(ws: Workspace, face: Face, area: AreaFeature, overlap: float):
    """(roll direction, centre, direction along the nearest border or None) in base of every tile,
    from the area's centre outwards, and the roll half-length.

    A flat area is covered by the greedy cover in its plane (borders followed, no tile over a
    neighbouring feature); a single-curved one by rows along its axes, kept where the roll line
    stays on it.
    """
    spec = face.spec
    half_roll = ROLL_SHARE * spec.length_m / 2
    if area.kind == "flat":
        axes = np.asarray(area.axes, dtype=float)
        mesh = ws.ctx.mould.mesh
        raster = _stamp_tiles.plane_raster(mesh.vertices, mesh.faces, np.asarray(area.faces), area.centroid, axes, area.normal, reach=0.25)
        # the tool's widest point from the face's axis: nearer a border than that, the tile may have to run along it
        reach = float(np.linalg.norm(face.whole.points[:, :2], axis=1).max()) + spec.width_m
        chosen, _ = _stamp_tiles.cover(raster, 2 * half_roll, spec.width_m, overlap, border_reach=reach)
        lines = [
            (t.roll_uv @ axes, area.centroid + t.centre_uv @ axes, None if t.border_uv is None else t.border_uv @ axes) for t in chosen
        ]
    else:
        roll, across, centres, _ = tiles(ws, face, area, overlap)
        lines, raster = [(roll, area.centroid + a * roll + b * across, None) for a, b in centres], None
    return _centre_outwards(lines, area, 2 * half_roll), half_roll, raster


def touch_up_lines(ws: Workspace, face: Face, area: AreaFeature, raster, strokes: list[Stroke], half_roll: float) -> list:
    """Tiles for the samples of a flat area the planned tiles do not press (by the contact model),
    rolling along the rows' directions or the nearest border."""
    if raster is None or not strokes:
        return []
    samples = ws.samples(area)
    missed = samples.points[~coverage(samples, planned_touch(ws, strokes)).covered]
    if not len(missed):
        return []
    axes = np.asarray(area.axes, dtype=float)
    direction = _stamp_tiles.rows_direction(raster)
    directions = [direction, np.array([-direction[1], direction[0]])]
    found = _stamp_tiles.patches(raster, (missed - area.centroid) @ axes.T, directions, 2 * half_roll, face.spec.width_m)
    found = found[:MAX_TOUCH_UPS]
    return [(t.roll_uv @ axes, area.centroid + t.centre_uv @ axes, None) for t in found]


def other_touch_ups(
    ws: Workspace,
    face: Face,
    area: AreaFeature,
    params: StampParams,
    raster,
    strokes: list[Stroke],
    failed: list,
    half_roll: float,
    skill: str,
) -> list[Stroke]:
    """For the spots of a flat area that touch-ups none of whose ways plans (``failed``: their
    lines; on the combined tool the other faces hit the dome beside them) were laid for and that
    are still missed (by the contact model), the next tiles that press each
    (``stamp_tiles.patch_options``, up to TOUCH_UP_OPTIONS) in turn until one plans: the spot is
    left only when none of them does (or MAX_OTHER_TOUCH_UPS have been tried in all: a tool that
    cannot reach there costs six ways each). One after the other from where the last stroke ended."""
    if not failed or not strokes:
        return []
    samples = ws.samples(area)
    missed = samples.points[~coverage(samples, planned_touch(ws, strokes)).covered]
    axes = np.asarray(area.axes, dtype=float)
    uv = (missed - area.centroid) @ axes.T
    length, width = 2 * half_roll, face.spec.width_m
    tried = [((centre - area.centroid) @ axes.T, roll @ axes.T) for roll, centre, _ in failed]
    near = np.zeros(len(missed), dtype=bool)  # under a failed touch-up's footprint
    for centre, roll in tried:
        d = uv - centre
        near |= (np.abs(d @ roll) <= length / 2) & (np.abs(d @ np.array([-roll[1], roll[0]])) <= width / 2)
    direction = _stamp_tiles.rows_direction(raster)
    directions = [direction, np.array([-direction[1], direction[0]])]
    spots = FeatureSamples(area.id, missed, np.ones(len(missed)))
    pressed = ~near
    out: list[Stroke] = []
    q = strokes[-1].trajectory.q[-1]
    budget = MAX_OTHER_TOUCH_UPS
    for i in np.flatnonzero(near):
        if pressed[i] or budget <= 0:
            continue
        options = _stamp_tiles.patch_options(raster, uv[i], directions, length, width)
        fresh = (t for t in options if not any(np.allclose(t.centre_uv, c) and np.allclose(t.roll_uv, r) for c, r in tried))
        for k, tile in enumerate(itertools.islice(fresh, min(TOUCH_UP_OPTIONS - 1, budget))):
            budget -= 1
            line = (tile.roll_uv @ axes, area.centroid + tile.centre_uv @ axes, None)
            planned, _ = _press_tiles(
                ws, face, area, params, [line], k, TOUCH_UP_OPTIONS - 1, half_roll, q, f"{skill} another way", False, False
            )
            now = coverage(spots, planned_touch(ws, planned)).covered if planned else pressed
            if planned and now[i]:
                out += planned
                q = planned[-1].trajectory.q[-1]
                pressed |= now
                break
    return out


def _centre_outwards(lines: list, area: AreaFeature, ring: float) -> list:
    """Tiles in rings ``ring`` wide round the area's centre, innermost first, each ring swept round
    (alternately one way and the other) so the arm moves to a neighbour, not across the area."""
    axes = np.asarray(area.axes, dtype=float)

    def key(line):
        d = line[1] - area.centroid
        k = int(np.linalg.norm(d) // ring)
        angle = math.atan2(float(d @ axes[1]), float(d @ axes[0]))
        return (k, angle if k % 2 == 0 else -angle)

    return sorted(lines, key=key)


def plan_feature(
    ws: Workspace, face: Face, feature, params: StampParams, q_now: np.ndarray, skill: str = "stamp", skipped: list[str] | None = None
) -> list[Stroke]:
    """The area's tiles and touch-ups. A tile none of whose ways plans fails the area, unless
    ``skipped`` is given: then its label and reason go there and the tile is left out (auto_drape
    finishes what the stamp cannot reach with another face)."""
    if not isinstance(feature, AreaFeature) or feature.family != "flat_or_single_curved":
        raise PlanningError(f"{skill}: {feature.id} is not a flat or single-curved area; the stamp rolls off only on those")
    lines, half_roll, raster = tile_lines(ws, face, feature, params.overlap)
    strokes = _press(ws, face, feature, params, lines, half_roll, q_now, skill, skipped=skipped)
    patch = touch_up_lines(ws, face, feature, raster, strokes, half_roll)
    if patch:
        failed: list[str] = []  # the touch-ups none of whose ways plans, by label
        touch_up = skill + " (touch-up)"
        strokes += _press(ws, face, feature, params, patch, half_roll, strokes[-1].trajectory.q[-1], touch_up, skipped=failed)
        labels = [_tile_label(touch_up, feature.id, k, len(patch)) + ": " for k in range(len(patch))]
        left = [line for line, label in zip(patch, labels) if any(f.startswith(label) for f in failed)]
        if not skipped:  # with tiles left out, a finisher presses whatever the stamp leaves (auto_drape)
            strokes += other_touch_ups(ws, face, feature, params, raster, strokes, left, half_roll, touch_up)
    if not strokes:
        raise PlanningError(f"{skill}: no tile's roll line lies on {feature.id}")
    return strokes


def _press(
    ws: Workspace,
    face: Face,
    feature,
    params: StampParams,
    lines: list,
    half_roll: float,
    q_now: np.ndarray,
    skill: str,
    required: bool = True,
    skipped: list[str] | None = None,
) -> list[Stroke]:
    """Each tile's stroke (see :func:`_press_tiles`), planned in pieces of TILES_PER_PIECE tiles.

    A plate takes hundreds of tiles, so they are not planned one after the other from where the
    last ended: each piece is planned from ``q_now`` on its own (on every core, see
    ``map_units``), then the pieces are joined in order as they arrive — a piece's first stroke re-linked by a
    free move from where the piece before it ended, or, where that swing cannot be made, the
    piece planned again from there. The strokes are the same on one worker or many."""
    q0 = np.asarray(q_now, dtype=float)
    pieces = [
        (
            face.spec.kind,
            feature,
            params,
            lines[a : a + TILES_PER_PIECE],
            a,
            len(lines),
            half_roll,
            q0,
            skill,
            required,
            skipped is not None,
        )
        for a in range(0, len(lines), TILES_PER_PIECE)
    ]

    units: list = [None] * len(pieces)
    strokes: list[Stroke] = []
    joined = {"next": 0, "q": q0}

    def join_ready() -> None:
        """Join the pieces that have arrived in order so far (while the workers plan the rest)."""
        while joined["next"] < len(pieces) and units[joined["next"]] is not None:
            args, (planned, left) = pieces[joined["next"]], units[joined["next"]]
            q = joined["q"]
            if planned and not np.array_equal(q, q0):
                try:
                    planned = [relink(ws, planned[0], q), *planned[1:]]
                except PlanningError:  # the swing from there touches the mould: the piece planned from there
                    planned, left = _press_tiles(
                        ws, face, feature, params, args[3], args[4], args[5], half_roll, q, skill, required, args[10]
                    )
            strokes.extend(planned)
            if skipped is not None:
                skipped.extend(left)
            if strokes:
                joined["q"] = strokes[-1].trajectory.q[-1]
            joined["next"] += 1

    def arrived(i: int, unit, remote: bool) -> None:
        if remote:  # planned in another process: its strokes are counted here
            for _ in unit[0]:
                progress.stroke_planned()
        units[i] = unit
        join_ready()

    with sharing(ws.ctx, "stamp", (ws, face)):
        map_units(ws.ctx, press_piece, pieces, lambda kind: face, on_result=arrived)
    assert joined["next"] == len(pieces)
    return strokes


def press_piece(
    ctx: PlanContext,
    kind: str,
    feature,
    params: StampParams,
    lines: list,
    first: int,
    total: int,
    half_roll: float,
    q_now: np.ndarray,
    skill: str,
    required: bool,
    skipping: bool,
) -> tuple[list[Stroke], list[str]]:
    """One piece of :func:`_press`: (strokes, tiles left out) of ``lines``, tiles ``first`` + 1 … of
    ``total``. Depends only on its arguments, so it runs in any process."""
    ws, face = shared(ctx, "stamp", lambda: _workspace_and_face(ctx, kind, skill))
    return _press_tiles(ws, face, feature, params, lines, first, total, half_roll, q_now, skill, required, skipping)


def _workspace_and_face(ctx: PlanContext, kind: str, skill: str) -> tuple[Workspace, Face]:
    """A worker's copy of the planner's workspace and stamp face (made as ``plan`` makes them)."""
    tool, spec = mounted_face(ctx, kind, skill)
    return Workspace.of(ctx, skill), make_face(ctx, tool, spec, roll_axis(spec))


def _press_tiles(
    ws: Workspace,
    face: Face,
    feature,
    params: StampParams,
    lines: list,
    first: int,
    total: int,
    half_roll: float,
    q_now: np.ndarray,
    skill: str,
    required: bool,
    skipping: bool,
) -> tuple[list[Stroke], list[str]]:
    """Each tile's stroke, one after the other from ``q_now``, rolled whichever way round plans; a
    tile none of whose ways plans fails the area, or (a touch-up, ``required`` False) is left out
    and coverage reports the spot, or (``skipping``) is left out and named in the second list."""
    strokes: list[Stroke] = []
    skipped: list[str] = []
    q = q_now
    for k, (roll, centre3, border) in enumerate(lines, start=first):
        label = _tile_label(skill, feature.id, k, total)
        across = np.cross(feature.normal, roll)
        errors = []
        # rolled either way, along the nearest border, or turned a quarter (a combined tool's other
        # faces stand out along the roll direction; beside a rising wall they must run along it)
        variants = [("", roll), (" reversed", -roll)]
        if border is not None:
            variants += [(" along the border", border), (" along the border reversed", -border)]
        variants += [(" turned", across), (" turned reversed", -across)]
        lines_of = {name: roll_line(ws, feature, direction, centre3, half_roll) for name, direction in variants}
        # the way round that the arm reaches with the least joint travel from where it is goes first
        variants.sort(key=lambda v: _reach_cost(face, lines_of[v[0]], q))
        ways = [(name,) for name, _ in variants if lines_of[name] is not None]
        try:
            stroke = (
                first_holding(
                    lambda name, branches=1: _plan_tile(ws, face, params, lines_of[name], q, feature.id, label + name, branches),
                    ways,
                    lambda name: name.strip() or "as laid",
                )
                if ways
                else None
            )
        except PlanningError as exc:
            errors.append(str(exc))
            stroke = None
        if stroke is None:
            if not errors or not required:
                continue  # every roll would leave the area, or a touch-up cannot be pressed: coverage reports the spot
            if not skipping:
                raise PlanningError("; ".join(errors))
            skipped.append(f"{label}: {errors[0]}")
            continue
        strokes.append(stroke)
        q = stroke.trajectory.q[-1]
    return strokes, skipped


def _tile_label(skill: str, feature_id: str, k: int, total: int) -> str:
    """How a tile is named in errors and in what a plan left out: tile ``k`` + 1 of ``total``
    (one place, as the touch-ups find their failed tiles in that list by it)."""
    return f"{skill}: {feature_id} tile {k + 1}/{total}"


def _reach_cost(face: Face, line, q_now: np.ndarray) -> float:
    """Joint travel [rad] from ``q_now`` to the nearest arm solution of a tile's first pose (inf
    when the roll line leaves the area or nothing reaches it)."""
    if line is None:
        return math.inf
    points, normals = line
    first = tile_path(rolloff_poses(face.spec, points, normals, 0.0), normals).T[0]
    solutions = analytic_solutions(face.plan_robot, first, q_now)
    return float(np.abs(solutions[0] - q_now).sum()) if solutions else 1e3


def _plan_tile(
    ws: Workspace, face: Face, params: StampParams, line, q: np.ndarray, feature_id: str, label: str, branches: int = 1
) -> Stroke:
    points, normals = line
    flat = tile_path(rolloff_poses(face.spec, points, normals, 0.0), normals)
    depth = pressing_depth(ws, face, flat, params.force_n, label)
    path = tile_path(rolloff_poses(face.spec, points, normals, depth), normals)
    return plan_stroke(
        ws, face, path, q, feature_id=feature_id, label=label, depth_m=depth, contact_speed=params.speed_m_s, branches=branches
    )


def roll_axis(spec) -> np.ndarray:
    """The roll axis point in the face's TCP frame (R towards the flange)."""
    T = np.eye(4)
    T[2, 3] = -spec.rolloff_radius_m
    return T


class StampSkill:
    name: ClassVar[str] = "stamp"
    Params: ClassVar[type[StampParams]] = StampParams

    def check(self, params: StampParams, ctx) -> list:
        return mounted_problems(ctx, ("stamp",), self.name) + feature_problems(ctx, [params.feature], ("feature",), self.name)

    def plan(self, ctx: PlanContext, params: StampParams):
        ws = Workspace.of(ctx, self.name)
        tool, spec = mounted_face(ctx, "stamp", self.name)
        feature = ws.feature(params.feature, self.name)
        face = make_face(ctx, tool, spec, roll_axis(spec))
        strokes = plan_feature(ws, face, feature, params, ctx.q_start, self.name)
        return make_plan(
            self.name,
            ws,
            strokes,
            {feature.id: ws.samples(feature)},
            f"{len(strokes)} roll-off tiles on {feature.id} with {spec.name} at {params.force_n:.0f} N",
        )

    def execute(self, plan, cell, control):
        return execute_contact(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list:
    return [StampSkill()]


def _plan_for_auto_drape(
    ws: Workspace, face: Face, feature, q_now: np.ndarray, *, force_n: float, skill: str, skipped: list[str] | None = None
) -> list[Stroke]:
    return plan_feature(ws, face, feature, StampParams(feature=feature.id, force_n=force_n), q_now, skill, skipped=skipped)


@hookimpl
def drapecell_register_feature_planners() -> list:
    # what the stamp cannot press of a flat area (beside the walls) the same tool's roller face finishes
    return [
        FeaturePlanner(
            "stamp",
            ("flat", "single_curved"),
            _plan_for_auto_drape,
            default_force_n=40.0,
            planning_tcp=roll_axis,
            finisher="roller",
            finish_feature_kinds=("flat",),
        )
    ]
