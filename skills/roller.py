"""``roller``: the silicone roller pressed into an inside edge's fillet, run along the edge.

The roller's axis lies along the edge (TCP y, yaw π/2) and its cylinder sits in the fillet. A
roller of radius r touches a fillet of radius R ≥ r over the arc where the gap between the two
circles, (R - r)(1 - cos φ), stays within the pressing tolerance; a wide fillet therefore gets
several passes side by side across it, each pressed along the fillet's normal there. A fillet
smaller than the roller (or a sharp inside edge) cannot be reached: planning refuses it.
Closed edges (a tray's inner corner) are run in overlapping segments so the wrist never winds;
a segment no holding of the roller can run whole (a singularity or the dome's wall somewhere
along it) is halved, each half from its own touch-down. The fillet's geometry — axis, radius,
middle, bend — is fitted to the mesh along the line (:func:`fillet_frames`).

The same roller finishes a flat area another face could not press all of (:func:`plan_area_passes`,
used by auto_drape where the combined tool's stamp cannot reach a tray's floor beside its walls):
there it rolls properly, its axis across the pass, in passes along the area's borders.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from pydantic import Field
from scipy.spatial import cKDTree

from drapecell.api import (
    PRESSING_TOLERANCE_M,
    EdgeFeature,
    Face,
    FeaturePlanner,
    Params,
    PlanContext,
    PlanningError,
    Stroke,
    Workspace,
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
    stamp_tiles,
    surface_path,
)

SEGMENT_M = 0.3  # longest single pass; closed or longer edges are run in overlapping segments
SEGMENT_OVERLAP_M = 0.02  # each way, between neighbouring segments
SMOOTH_HALF_POINTS = 6  # the fillet's axis and middle normal are fitted over ±24 mm of line
SLAB_M = 0.006  # half-thickness of the band cross-section that gives the fillet's radius and axis
NEIGHBOUR_REACH_M = 0.008  # how far past the fillet its neighbouring surfaces are looked at
PATH_SMOOTHING_M = 0.0002  # RMS the path may miss the fitted axis by: the facets' last 0.1–0.3 mm of noise turned the roller 2–5° per point
LINE_STEP_M = 0.004
APPROACH_M = 0.03
# turns about the roller's own axis, tried in order: the combined tool's other faces stand 60–120°
# round that axis from the roller and must clear both surfaces of the fillet (in the dome's, only
# the holder leaning 40–60° off the fillet's middle lets them)
TILTS_RAD = tuple(math.radians(d) for d in (0, 20, -20, 40, -40, 55, -55))
# the roller is symmetric end to end: held half-turned about the normal it presses the same line,
# while a combined tool's other faces swing to the edge's other side and the wrist to another branch
YAWS_RAD = (math.pi / 2, -math.pi / 2)
AREA_PASS_INSET_M = 0.001  # a pass along an area's border runs this much nearer it than half the roller's width
AREA_PASS_RUN_ON_M = 0.012  # and on past the last missed point it presses, each way
AREA_PASS_MIN_TURN_M = 0.02  # a pass turning tighter is cut there (the wrist would spin round the turn)
AREA_PASS_EXTENSION_M = 0.08  # how far a cut pass may run on straight
SHORTEST_SEGMENT_M = 0.06  # a segment no pose can run whole is split, down to this (a re-grip per piece)


class RollerParams(Params):
    feature: str = Field(description="an inside edge of the mould, e.g. 'edge-0'")
    force_n: float = Field(25.0, gt=0.0, description="pressing force [N], within the tool's limits")
    speed_m_s: float = Field(0.1, gt=0.0, le=0.25, description="TCP speed in contact [m/s]")
    overlap: float = Field(0.2, ge=0.0, lt=0.9, description="share of a pass's pressed arc neighbouring passes overlap")


def pass_angles(
    fillet_radius: float,
    roller_radius: float,
    bend_rad: float,
    overlap: float,
    tolerance: float = PRESSING_TOLERANCE_M,
    band_half_rad: float = 0.0,
) -> np.ndarray:
    """Angles (about the edge, from the fillet's middle) of the passes that press the whole fillet arc.

    ``band_half_rad``: how far (seen from the fillet's axis) the edge's band of faces reaches each
    side; where it reaches past the fillet onto a neighbouring surface, the outermost passes move
    out to the fillet's end (never past it: beyond, the roller would press the surface's side).
    """
    gap = fillet_radius - roller_radius
    half_cover = math.pi if gap <= tolerance else math.acos(1.0 - tolerance / gap)
    half_band = bend_rad / 2
    reach = min(max(half_band, band_half_rad) - half_cover, half_band)
    if reach <= 0.0:
        return np.array([0.0])
    n = int(math.ceil(2 * reach / (2 * half_cover * (1.0 - overlap)) - 1e-9)) + 1
    angles = np.linspace(-reach, reach, n)
    return angles[np.argsort(np.abs(angles), kind="stable")]


def _rotate(v: np.ndarray, axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of rows of ``v`` about rows of unit ``axis`` by ``angle``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    return v * c + np.cross(axis, v) * s + axis * np.einsum("ij,ij->i", axis, v)[:, None] * (1 - c)


def resample(line: np.ndarray) -> tuple[np.ndarray, bool]:
    """The polyline every LINE_STEP_M (closed: the first point not repeated at the end), and whether it is closed."""
    closed = len(line) > 3 and np.linalg.norm(line[0] - line[-1]) < 0.01
    if closed and np.linalg.norm(line[0] - line[-1]) > 1e-9:
        line = np.vstack([line, line[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(line, axis=0), axis=1))])
    n = max(int(math.ceil(s[-1] / LINE_STEP_M)), 1) + 1
    t = np.linspace(0.0, s[-1], n)
    pts = np.stack([np.interp(t, s, line[:, k]) for k in range(line.shape[1])], axis=1)
    return (pts[:-1], True) if closed else (pts, False)


def _smooth(values: np.ndarray, closed: bool, half: int) -> np.ndarray:
    """Local cubic fits over 2·half + 1 neighbours along the line (wrapping round a closed one): the
    mesh's facet noise goes, a curve's bend stays (a moving average would pull a tight corner in)."""
    from scipy.signal import savgol_filter

    window = min(2 * half + 1, len(values) - (1 - len(values) % 2))
    if window <= 3:
        return values.copy()
    return savgol_filter(values, window, 3, axis=0, mode="wrap" if closed else "interp")


def _robust_smooth(values: np.ndarray, closed: bool, half: int, floor: float) -> np.ndarray:
    """:func:`_smooth`, with the points far off the first fit (a mesh seam's lopsided cross-sections:
    over 3 median residuals and ``floor``) replaced by their neighbours before the second."""
    fit = _smooth(values, closed, half)
    residual = np.linalg.norm(values - fit, axis=1)
    bad = residual > max(3.0 * float(np.median(residual)), floor)
    if not bad.any() or bad.all():
        return fit
    index = np.arange(len(values))
    good = index[~bad]
    cleaned = values.copy()
    for j in range(values.shape[1]):
        if closed:
            cleaned[bad, j] = np.interp(index[bad], good, values[good, j], period=len(values))
        else:
            cleaned[bad, j] = np.interp(index[bad], good, values[good, j])
    return _smooth(cleaned, closed, half)


@dataclass
class FilletFrames:
    """The fillet along a resampled edge line, point by point."""

    axis: np.ndarray  # N × 3, the fillet's axis (centre of its arc)
    tangent: np.ndarray  # N × 3
    middle: np.ndarray  # N × 3, unit outward normal at the fillet's middle
    radius_m: float  # the fillet's radius, fitted to the band's faces
    half_band_rad: float  # half the bend: how far the neighbouring surfaces' normals turn from the middle
    band_reach_rad: float = 0.0  # how far the edge's faces reach, seen from the axis (past the fillet onto a surface)

    def piece(self, run: np.ndarray) -> "FilletFrames":
        return FilletFrames(self.axis[run], self.tangent[run], self.middle[run], self.radius_m, self.half_band_rad, self.band_reach_rad)

    def halves(self) -> tuple["FilletFrames", "FilletFrames"]:
        """Two halves overlapping by SEGMENT_OVERLAP_M."""
        count = len(self.axis)
        mid, lap = count // 2, int(round(SEGMENT_OVERLAP_M / 2 / LINE_STEP_M))
        return self.piece(np.arange(0, mid + lap + 1)), self.piece(np.arange(mid - lap, count))


def fillet_frames(ws: Workspace, feature, pts: np.ndarray, closed: bool) -> FilletFrames:
    """The fillet's axis, middle normal, radius and band width along the resampled edge line.

    A detected edge line wanders across its fillet from one facet to the next (its points are mesh
    points on the band), so neither its points nor the facets' normals under them say where the
    fillet's middle is. Every cross-section of the band is taken instead: the band faces within a
    thin slab across the line. Their area-weighted mean normal is the fillet's middle normal (the
    bisector of the two surfaces it joins); each face's centroid c and normal n satisfy c + R·n = the
    axis point, so R follows from a least-squares fit per cross-section (their median is the
    fillet's: the geometry's estimate, from curvature, read 15 mm for the dome's 20 mm fillet), and
    the axis from every face with that R. The middle and the bend come from the two
    surfaces beside the fillet (:func:`_between_neighbours`).
    """
    from scipy.spatial import cKDTree

    mesh = ws.ctx.mould.mesh
    band = np.asarray(feature.faces, dtype=int)
    if band.size == 0:
        raise PlanningError(f"{feature.id}: the edge has no fillet faces to press into")
    tri = mesh.vertices[mesh.faces[band]]
    centroids = tri.mean(axis=1)
    areas = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    normals = ws.mould.face_normals[band]
    smooth_line = _smooth(pts, closed, SMOOTH_HALF_POINTS)
    tangent = np.gradient(np.vstack([smooth_line[-1:], smooth_line, smooth_line[:1]]) if closed else smooth_line, axis=0)
    tangent = tangent[1:-1] if closed else tangent
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    reach = 1.5 * max(feature.width_m, feature.radius_m * feature.bend_angle_rad) + SLAB_M
    tree = cKDTree(centroids)
    axis = np.empty_like(pts)
    middle = np.empty_like(pts)
    radii = np.full(len(pts), np.nan)
    slabs = []
    for i, near in enumerate(tree.query_ball_point(smooth_line, reach)):
        near = np.asarray(near, dtype=int)
        for slab in (SLAB_M, 2 * SLAB_M, 4 * SLAB_M):
            chosen = near[np.abs((centroids[near] - smooth_line[i]) @ tangent[i]) < slab]
            if chosen.size >= 3:
                break
        if chosen.size == 0:
            raise PlanningError(f"{feature.id}: no fillet faces across the edge at {np.round(pts[i], 3).tolist()}")
        slabs.append(chosen)
        w = areas[chosen]
        middle[i] = w @ normals[chosen]
        radii[i] = _radius_fit(centroids[chosen], normals[chosen], w)
    radius = float(np.nanmedian(radii)) if np.isfinite(radii).any() else feature.radius_m
    for i, chosen in enumerate(slabs):  # with one radius for the whole fillet, each face points at the axis
        w = areas[chosen]
        axis[i] = w @ (centroids[chosen] + radius * normals[chosen]) / w.sum()
    axis = _robust_smooth(axis, closed, SMOOTH_HALF_POINTS, 0.0003)
    middle, half_band = _between_neighbours(ws, axis, tangent, middle, radius)
    middle = _robust_smooth(middle, closed, SMOOTH_HALF_POINTS, 0.02)
    middle -= np.einsum("ij,ij->i", middle, tangent)[:, None] * tangent
    middle /= np.linalg.norm(middle, axis=1, keepdims=True)
    across = np.cross(tangent, middle)
    reach = []  # the farther side of each cross-section (a detected band can be lopsided)
    for i, c in enumerate(slabs):
        phi = np.arctan2(-(centroids[c] - axis[i]) @ across[i], -(centroids[c] - axis[i]) @ middle[i])
        reach.append(max(np.percentile(phi, 99), -np.percentile(phi, 1)))
    # the passes are the same all along: they must reach where the band reaches farthest (95th percentile)
    return FilletFrames(axis, tangent, middle, radius, float(np.median(half_band)), float(np.percentile(reach, 95)))


def _between_neighbours(
    ws: Workspace, axis: np.ndarray, tangent: np.ndarray, guess: np.ndarray, radius: float
) -> tuple[np.ndarray, np.ndarray]:
    """(middle normal, half bend) per cross-section, from the two surfaces the fillet joins: every
    mould face across the line within ``radius`` + NEIGHBOUR_REACH_M of the axis, whose normals turn
    (about the tangent) from one surface's to the other's; the middle is halfway between the two
    extremes. The band's own mean normal leans to whichever side the detected band reaches farther."""
    from scipy.spatial import cKDTree

    mesh = ws.ctx.mould.mesh
    centroids = mesh.vertices[mesh.faces].mean(axis=1)
    normals = ws.mould.face_normals
    middle = np.empty_like(guess)
    half = np.empty(len(axis))
    for i, near in enumerate(cKDTree(centroids).query_ball_point(axis, radius + NEIGHBOUR_REACH_M)):
        near = np.asarray(near, dtype=int)
        m = guess[i] / np.linalg.norm(guess[i])
        b = np.cross(tangent[i], m)
        near = near[(np.abs((centroids[near] - axis[i]) @ tangent[i]) < SLAB_M) & (normals[near] @ m > 0.0)]
        if near.size < 4:
            middle[i], half[i] = m, np.nan
            continue
        theta = np.arctan2(normals[near] @ b, normals[near] @ m)
        lo, hi = np.percentile(theta, 2), np.percentile(theta, 98)
        c = 0.5 * (lo + hi)
        middle[i] = math.cos(c) * m + math.sin(c) * b
        half[i] = 0.5 * (hi - lo)
    return middle, half[np.isfinite(half)] if np.isfinite(half).any() else np.array([0.0])


def _radius_fit(c: np.ndarray, n: np.ndarray, w: np.ndarray) -> float:
    """R (and an axis point a) minimising Σ w |c + R n - a|² over one cross-section; NaN when the
    normals are too alike to tell (less than ~6° apart) or the fit is not a fillet."""
    spread = np.linalg.norm(n - n.mean(axis=0), axis=1).max()
    if len(c) < 3 or spread < 0.1:
        return float("nan")
    sw = np.sqrt(w)[:, None, None]
    A = np.concatenate([-np.repeat(np.eye(3)[None], len(c), axis=0), n[:, :, None]], axis=2) * sw
    b = -c[:, :, None] * sw
    radius = float(np.linalg.lstsq(A.reshape(-1, 4), b.reshape(-1), rcond=None)[0][3])
    return radius if radius > 0.0 else float("nan")


def segments(count: int, closed: bool) -> list[np.ndarray]:
    """Index runs into a resampled line of ``count`` points: overlapping pieces of at most SEGMENT_M."""
    length = (count if closed else count - 1) * LINE_STEP_M
    if length <= SEGMENT_M and not closed:
        return [np.arange(count)]
    pieces = max(int(math.ceil(length / SEGMENT_M)), 2 if closed else 1)
    bounds = np.linspace(0.0, length, pieces + 1) / LINE_STEP_M
    lap = SEGMENT_OVERLAP_M / LINE_STEP_M
    runs = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        lo, hi = int(math.floor(a - lap)), int(math.ceil(b + lap))
        if not closed:
            lo, hi = max(lo, 0), min(hi, count - 1)
        runs.append(np.arange(lo, hi + 1) % count)
    return runs


def about_axis(untilted, tilted, radius: float):
    """``tilted`` moved so that each pose's roller axis (radius above the TCP) is where ``untilted`` has it:
    a turn about the roller's own axis leaves its contact in the fillet unchanged."""
    from drapecell.api import ToolPath

    up = np.array([0.0, 0.0, -radius])
    T = tilted.T.copy()
    T[:, :3, 3] += untilted.T[:, :3, :3] @ up - tilted.T[:, :3, :3] @ up
    p = T[:, :3, 3]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    return ToolPath(T, s, tilted.stops.copy(), tilted.kind.copy())


def plan_feature(ws: Workspace, face: Face, feature, params: RollerParams, q_now: np.ndarray, skill: str = "roller") -> list[Stroke]:
    """All passes of the roller in one inside edge's fillet."""
    if not isinstance(feature, EdgeFeature) or feature.kind != "inside":
        raise PlanningError(f"{skill}: {feature.id} is not an inside edge; the roller drapes inside edges")
    r = face.spec.radius_m
    if feature.sharp:
        raise PlanningError(
            f"{skill}: inside edge {feature.id} is sharp (no fillet above {feature.resolution_m * 1000:.1f} mm "
            f"resolved); the {r * 1000:.1f} mm roller cannot reach its bottom"
        )
    if feature.radius_m < r:
        raise PlanningError(
            f"{skill}: the fillet of {feature.id} has radius {feature.radius_m * 1000:.1f} mm, smaller than "
            f"the roller's {r * 1000:.1f} mm; the roller cannot press into its bottom"
        )
    strokes: list[Stroke] = []
    q = q_now
    todo = []
    for line in feature.polylines:
        pts, closed = resample(line)
        if not closed and len(pts) > 6:
            pts = pts[2:-2]  # a mould's border bends the normals; the roller's width still covers the ends
        frames = fillet_frames(ws, feature, pts, closed)
        if frames.radius_m < r:
            raise PlanningError(
                f"{skill}: the fillet of {feature.id} has radius {frames.radius_m * 1000:.1f} mm (fitted to its "
                f"faces), smaller than the roller's {r * 1000:.1f} mm; the roller cannot press into its bottom"
            )
        bend = 2 * frames.half_band_rad if frames.half_band_rad > 0 else feature.bend_angle_rad
        angles = pass_angles(frames.radius_m, r, bend, params.overlap, band_half_rad=frames.band_reach_rad)
        todo += [(frames.piece(run), a) for run in segments(len(pts), closed) for a in angles]
    holdings: list[tuple[float, float]] = []  # the (tilt, yaw) that planned last, tried first next
    for k, (frames, angle) in enumerate(todo):
        for stroke in plan_pass(ws, face, feature, params, frames, angle, q, f"{skill}: {feature.id} pass {k + 1}/{len(todo)}", holdings):
            strokes.append(stroke)
            q = stroke.trajectory.q[-1]
    return strokes


def plan_pass(
    ws: Workspace,
    face: Face,
    feature,
    params: RollerParams,
    frames: FilletFrames,
    angle: float,
    q: np.ndarray,
    label: str,
    holdings: list[tuple[float, float]],
    yaws: tuple[float, ...] = YAWS_RAD,
) -> list[Stroke]:
    """One pass along a segment (its fillet frames) at ``angle`` across the fillet: the first holding
    of the roller (tilt about its axis, either way round) that plans, or — when none runs the whole
    segment, as on a closed fillet where the wrist meets a singularity somewhere round the loop —
    the two halves, each from its own touch-down, as a laminator re-grips."""
    r = face.spec.radius_m
    n_k = _rotate(frames.middle, frames.tangent, np.full(len(frames.axis), angle))
    points = frames.axis - frames.radius_m * n_k
    tried = [h for h in holdings[-1:] if h[1] in yaws] + [(t, y) for t in TILTS_RAD for y in yaws if (t, y) not in holdings[-1:]]

    def attempt(tilt: float, yaw: float, branches: int = 1) -> Stroke:
        flat = about_axis(
            surface_path(points, n_k, yaw_rad=yaw, clearance=APPROACH_M, smoothing=PATH_SMOOTHING_M),
            surface_path(points, n_k, yaw_rad=yaw, tilt_rad=tilt, clearance=APPROACH_M, smoothing=PATH_SMOOTHING_M),
            r,
        )
        depth = pressing_depth(ws, face, flat, params.force_n, label)
        path = regulate_depth(ws, face, flat, depth, params.force_n)
        stroke = plan_stroke(
            ws, face, path, q, feature_id=feature.id, label=label, depth_m=depth, contact_speed=params.speed_m_s, branches=branches
        )
        holdings.append((tilt, yaw))
        return stroke

    try:
        return [first_holding(attempt, tried, lambda tilt, yaw: f"tilt {math.degrees(tilt):+.0f}°{'' if yaw == yaws[0] else ' turned'}")]
    except PlanningError:
        if len(frames.axis) * LINE_STEP_M / 2 < SHORTEST_SEGMENT_M:
            raise
    first, second = frames.halves()
    strokes = plan_pass(ws, face, feature, params, first, angle, q, label + "a", holdings, yaws)
    return strokes + plan_pass(ws, face, feature, params, second, angle, strokes[-1].trajectory.q[-1], label + "b", holdings, yaws)


def area_lines(ws: Workspace, area, missed: np.ndarray, width: float, overlap: float) -> list[tuple[np.ndarray, bool]]:
    """Lines on a flat area along its borders with other features that roll over ``missed`` points
    (what the stamp could not press: a tray's floor beside its walls, where the tool's other faces
    would hit them): contours at the pass pitch from the border, the first half a roller's width
    off it, kept where they pass missed points and run on a little past them. A contour turning
    tighter than AREA_PASS_MIN_TURN_M (an inner one round a plan corner: the wrist would spin) is
    cut there, and the pieces run on straight past the cut until they meet the first pass's band:
    together they press the corner the turn would have. (plane points, closed) per line."""
    import cv2

    PIXEL_M, plane_raster = stamp_tiles.PIXEL_M, stamp_tiles.plane_raster

    axes = np.asarray(area.axes, dtype=float)
    mesh = ws.ctx.mould.mesh
    raster = plane_raster(mesh.vertices, mesh.faces, np.asarray(area.faces), area.centroid, axes, area.normal, reach=0.05)
    uv = (missed - area.centroid) @ axes.T
    distance = raster.lookup(raster.to_blocked, uv, np.inf)
    uv, distance = uv[np.isfinite(distance)], distance[np.isfinite(distance)]
    pitch = width * (1.0 - overlap)
    first = width / 2 - AREA_PASS_INSET_M
    level = np.maximum(np.rint((distance - first) / pitch), 0).astype(int)
    runs: list[tuple[np.ndarray, bool]] = []
    run_on = int(math.ceil(AREA_PASS_RUN_ON_M / PIXEL_M))
    for k in sorted(set(level.tolist())):
        near = (raster.to_blocked < first + k * pitch).astype(np.uint8)
        contours, _ = cv2.findContours(near, cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
        targets = cKDTree(uv[level == k])
        for contour in contours:
            c_uv = raster.origin + contour[:, 0, :].astype(float) * PIXEL_M
            if len(c_uv) < 8 or not raster.lookup(raster.inside, c_uv, False).any():
                continue
            hit = np.isfinite(targets.query(c_uv, distance_upper_bound=width / 2)[0])
            if not hit.any():
                continue
            keep = np.convolve(np.r_[hit[-run_on:], hit, hit[:run_on]].astype(int), np.ones(2 * run_on + 1), "valid") > 0
            keep &= raster.lookup(raster.inside, c_uv, False)
            runs += [(c_uv[r], closed) for r, closed in _runs(keep)]
    lines = []
    for line, closed in runs:
        pts, closed = resample(np.vstack([line, line[:1]]) if closed else line)
        if len(pts) < 4:
            continue
        pts = _smooth(pts, closed, 3)  # the raster's contour steps a pixel at a time
        tangent = np.gradient(pts, axis=0, edge_order=1)
        heading = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
        turn = np.abs(np.gradient(heading)) / LINE_STEP_M
        tight = np.convolve(np.pad(turn, 1, mode="wrap" if closed else "edge"), np.ones(3) / 3, "valid") > 1.0 / AREA_PASS_MIN_TURN_M
        if not tight.any():
            lines.append((pts, closed))
            continue
        for r, _ in _runs(~tight, closed):
            ends = [r[0] > 0 or closed, r[-1] < len(pts) - 1 or closed]  # cut at a turn (not where the run ends)
            trim = 3  # the smoothed line still turns this many points into the piece
            piece = pts[r][trim if ends[0] else 0 : len(r) - (trim if ends[1] else 0)]
            if len(piece) < 3:
                continue
            span = min(5, len(piece) - 1)  # the direction it runs on in: its last 20 mm
            if ends[0]:
                piece = np.vstack([_run_straight(raster, piece[0], piece[0] - piece[span], first)[::-1], piece])
            if ends[1]:
                piece = np.vstack([piece, _run_straight(raster, piece[-1], piece[-1] - piece[-1 - span], first)])
            lines.append((piece, False))
    return [(area.centroid + line @ axes, closed) for line, closed in lines if len(line) >= 4]


def _runs(keep: np.ndarray, closed: bool = True) -> list[tuple[np.ndarray, bool]]:
    """Index runs of ``keep`` round a closed line (or along an open one): (indices, whole loop)."""
    if keep.all():
        return [(np.arange(len(keep)), closed)]
    if not keep.any():
        return []
    start = int(np.argmin(keep)) if closed else 0
    order = np.roll(np.arange(len(keep)), -start)
    out, run = [], []
    for i in list(order) + [-1]:
        if i >= 0 and keep[i]:
            run.append(i)
        elif run:
            out.append((np.array(run), False))
            run = []
    return out


def _run_straight(raster, end: np.ndarray, direction: np.ndarray, nearest: float) -> np.ndarray:
    """Points on from ``end`` along ``direction`` (plane uv), every LINE_STEP_M, while they stay on
    the area and no nearer its border than ``nearest``, at most AREA_PASS_EXTENSION_M."""
    direction = direction / np.linalg.norm(direction)
    steps = np.arange(1, int(AREA_PASS_EXTENSION_M / LINE_STEP_M) + 1) * LINE_STEP_M
    ahead = end + steps[:, None] * direction
    ok = raster.lookup(raster.inside, ahead, False) & (raster.lookup(raster.to_blocked, ahead, -1.0) >= nearest - 1e-3)
    return ahead[: int(np.argmin(ok)) if not ok.all() else len(ok)]


def plan_area_passes(
    ws: Workspace,
    face: Face,
    area,
    missed: np.ndarray,
    params: RollerParams,
    q_now: np.ndarray,
    skill: str = "roller",
    failed: list[str] | None = None,
) -> list[Stroke]:
    """Passes rolling the roller over what another face missed on a flat area, its axis across the
    pass (it rolls, pressing a band its width wide). Passes no holding can run are left out (named
    in ``failed``): the coverage reports what stays unpressed."""
    r, width = face.spec.radius_m, face.spec.width_m
    lines = area_lines(ws, area, missed, width, params.overlap)
    strokes: list[Stroke] = []
    holdings: list[tuple[float, float]] = []
    q = q_now
    normal = np.asarray(area.normal, dtype=float)
    pieces = [pts[run] for pts, closed in lines for run in segments(len(pts), closed)]
    for k, pts in enumerate(pieces):
        tangent = np.gradient(pts, axis=0)
        tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
        n = np.repeat(normal[None], len(pts), axis=0)
        frames = FilletFrames(pts + r * n, tangent, n, r, 0.0)
        try:
            planned = plan_pass(
                ws, face, area, params, frames, 0.0, q, f"{skill}: {area.id} pass {k + 1}/{len(pieces)}", holdings, yaws=(0.0, math.pi)
            )
        except PlanningError as exc:
            if failed is not None:
                failed.append(str(exc))
            continue
        strokes += planned
        q = planned[-1].trajectory.q[-1]
    return strokes


class RollerSkill:
    name: ClassVar[str] = "roller"
    Params: ClassVar[type[RollerParams]] = RollerParams

    def check(self, params: RollerParams, ctx) -> list:
        return mounted_problems(ctx, ("roller",), self.name) + feature_problems(ctx, [params.feature], ("feature",), self.name)

    def plan(self, ctx: PlanContext, params: RollerParams):
        ws = Workspace.of(ctx, self.name)
        tool, spec = mounted_face(ctx, "roller", self.name)
        feature = ws.feature(params.feature, self.name)
        face = make_face(ctx, tool, spec)
        strokes = plan_feature(ws, face, feature, params, ctx.q_start, self.name)
        return make_plan(
            self.name,
            ws,
            strokes,
            {feature.id: ws.samples(feature)},
            f"{len(strokes)} passes in {feature.id} with {spec.name} at {params.force_n:.0f} N",
        )

    def execute(self, plan, cell, control):
        return execute_contact(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list:
    return [RollerSkill()]


def _plan_for_auto_drape(
    ws: Workspace, face: Face, feature, q_now: np.ndarray, *, force_n: float, skill: str, skipped: list[str] | None = None
) -> list[Stroke]:
    return plan_feature(ws, face, feature, RollerParams(feature=feature.id, force_n=force_n), q_now, skill)


def _finish_area(
    ws: Workspace, face: Face, area, missed: np.ndarray, q_now: np.ndarray, *, force_n: float, skill: str, failed: list[str]
) -> list[Stroke]:
    return plan_area_passes(ws, face, area, missed, RollerParams(feature=area.id, force_n=force_n), q_now, skill, failed)


@hookimpl
def drapecell_register_feature_planners() -> list:
    return [FeaturePlanner("roller", ("inside",), _plan_for_auto_drape, default_force_n=25.0, finish_area=_finish_area)]
