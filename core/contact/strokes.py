"""What the contact skills share: the mounted tool's face, strokes planned with contact and
collision checks, the plan they make, and an ``execute`` that reports force and coverage.

Every stroke is: a free joint move (lifted clear of the mould when the direct one would touch it)
to the stroke's approach point, then approach, contact and retract along the TCP path. Before a
stroke is accepted its whole motion is checked against the mould with the tool body's geometry
(only the working face may touch) and its predicted pressing force against the caps. Skills ask
for a force in newtons; the pressing depth that gives it comes from the contact model.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from drapecell.core.contact.collision import MouldDistance, ToolGeometry, body_clearance, tool_geometry
from drapecell.core.contact.force import PlannedTouch, PressedFace, area_stiffness, depth_for_force, face_contact, force_cap
from drapecell.core.contact.coverage import FeatureSamples, coverage, feature_samples
from drapecell.core.errors import PlanningError
from drapecell.core.limits import APPROACH_TCP_SPEED_M_S, COLLABORATIVE_TCP_SPEED_M_S
from drapecell.core.motion.ik import IkSolver
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.motion.kinematics import BatchKinematics
from drapecell.core.motion.plan import plan_tool_path
from drapecell.core.motion.surface_path import CONTACT, ToolPath
from drapecell.core.motion.trajectory import Trajectory
from drapecell.core.motion.seeded import analytic_solutions, ik_seeds  # noqa: F401 - part of this library's surface
from drapecell.core.motion.validate import validate_trajectory
from drapecell.core.robot import RobotModel
from drapecell.core.skill import Plan, PlanContext
from drapecell.core.tools import face_of

LIFT_M = 0.06  # a free move that would touch the mould goes up this far first (base z)
FREE_SPEED_FRACTION = 0.6  # of the collaborative joint limits, for free moves near the mould
FREE_CAP_MARGIN = 0.95  # a free move is slowed until its TCP peaks this far under the recipe's cap
FREE_MOVE_BRANCHES = 3  # arm configurations a stroke's path is tried on when the free move to one touches the mould
BRANCH_APART_RAD = 0.5  # configurations this close in every joint count as one
CLEARANCE_SAMPLE_M = 0.002  # the collision check looks at the TCP at least this often along a motion


# --- the mounted tool --------------------------------------------------------------------
def mounted_face(ctx: PlanContext, kind: str, skill: str):
    """(tool, face) for ``kind`` on the tool in ``cell.tool``; a PlanningError says what to mount."""
    name = ctx.recipe.model.cell.tool
    if name is None:
        raise PlanningError(f"{skill}: no tool is mounted (set cell.tool to a {kind} or the combined tool)")
    tool = ctx.tools.get(name)
    if tool is None:
        raise PlanningError(f"{skill}: cell.tool {name!r} is not offered by any tool plugin; known: {', '.join(sorted(ctx.tools))}")
    face = face_of(tool, kind)
    if face is None:
        raise PlanningError(f"{skill}: the mounted tool {name!r} has no {kind} face; mount a {kind} or a combined tool with one")
    return tool, face


@dataclass
class Face:
    """One working face with everything planning and evaluation need, in its TCP frame."""

    tool: Any  # the mounted tool (single or combined)
    spec: Any  # the face's spec
    geometry: ToolGeometry
    robot: RobotModel  # the arm with this face's TCP
    ik: IkSolver
    stiffness: float
    T_tcp_plan: np.ndarray  # the planning TCP in the face TCP frame (identity but for the stamp's roll axis)
    plan_robot: RobotModel
    plan_ik: IkSolver
    whole: ToolGeometry | None = None  # every sample as body: what a free move must keep off the mould

    def __post_init__(self) -> None:
        if self.whole is None:
            g = self.geometry
            self.whole = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))


def make_face(ctx: PlanContext, tool, spec, T_tcp_plan: np.ndarray | None = None) -> Face:
    bare = ctx.robot
    T_flange_tcp = np.asarray(spec.tcp_from_flange, dtype=float)
    robot = RobotModel(bare.name, bare.urdf, T_flange_tcp=T_flange_tcp)
    T_tcp_plan = np.eye(4) if T_tcp_plan is None else np.asarray(T_tcp_plan, dtype=float)
    plan_robot = robot if np.allclose(T_tcp_plan, np.eye(4)) else RobotModel(bare.name, bare.urdf, T_flange_tcp=T_flange_tcp @ T_tcp_plan)
    ik = IkSolver(robot)
    return Face(
        tool,
        spec,
        tool_geometry(tool, spec),
        robot,
        ik,
        area_stiffness(spec),
        T_tcp_plan,
        plan_robot,
        ik if plan_robot is robot else IkSolver(plan_robot),
    )


@dataclass
class Workspace:
    """The mould as the contact skills see it: distances, features, and the free-move cap."""

    ctx: PlanContext
    mould: MouldDistance
    features: Any
    free_cap: float

    @classmethod
    def of(cls, ctx: PlanContext, skill: str) -> "Workspace":
        if ctx.mould is None:
            raise PlanningError(f"{skill}: the recipe has no mould")
        return cls(ctx, MouldDistance(ctx.mould.mesh), ctx.mould.features(), float(ctx.recipe.model.safety.free_move_tcp_speed_m_s))

    def feature(self, feature_id: str, skill: str):
        for f in self.features.all():
            if f.id == feature_id:
                return f
        known = ", ".join(f.id for f in self.features.all())
        raise PlanningError(f"{skill}: the mould has no feature {feature_id!r}; its features: {known}")

    def samples(self, feature) -> FeatureSamples:
        return feature_samples(feature, self.ctx.mould.mesh)

    def surface_normals(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Closest mould points and their face normals (outward, towards the ply)."""
        _, closest, faces = self.mould.query(points)
        return closest, self.mould.face_normals[faces]


# --- strokes -----------------------------------------------------------------------------
def stations(length: float, width: float, overlap: float, closed: bool = False) -> np.ndarray:
    """Stroke centres along a line of ``length`` [m] so ``width``-wide strokes overlapping by the
    share ``overlap`` cover it end to end, ordered from the middle outwards (alternating sides)."""
    pitch = width * (1.0 - overlap)
    if closed:
        n = max(int(np.ceil(length / pitch - 1e-9)), 1)
        s = np.arange(n) * length / n
        order = sorted(range(n), key=lambda i: (min(i, n - i), i > n - i))
        return s[order]
    if length <= width:
        return np.array([length / 2])
    n = int(np.ceil((length - width) / pitch - 1e-9)) + 1
    s = np.linspace(width / 2, length - width / 2, n)
    mid = (length) / 2
    return s[np.argsort(np.abs(s - mid) + 1e-9 * (s > mid), kind="stable")]


@dataclass
class Stroke:
    """One planned stroke: a trajectory (free move + approach, contact, retract) on one face."""

    feature_id: str
    face: Face
    trajectory: Trajectory
    contact: slice  # the samples of ``trajectory`` that follow ``path``
    path: ToolPath  # planning-TCP poses in base
    depth_m: float
    planned_force_n: np.ndarray  # at the contact points of ``path``
    clearance_m: float
    validation: dict = field(default_factory=dict)
    label: str = ""
    touched: PlannedTouch | None = field(default=None, repr=False, compare=False)  # see planned_touch

    @property
    def tcp_from_flange(self) -> np.ndarray:
        """The TCP the trajectory was planned and is validated at (the face's, or the stamp's roll axis)."""
        return np.asarray(self.face.spec.tcp_from_flange, dtype=float) @ self.face.T_tcp_plan

    @property
    def face_poses(self) -> np.ndarray:
        """Face-TCP poses of the path."""
        return self.path.T @ np.linalg.inv(self.face.T_tcp_plan)


def _subsample(q: np.ndarray, robot: RobotModel, spacing: float = CLEARANCE_SAMPLE_M) -> np.ndarray:
    """Indices of samples about ``spacing`` of TCP travel apart (ends included)."""
    return _spaced(BatchKinematics(robot).tcp_poses(q)[:, :3, 3], spacing)


def _spaced(p: np.ndarray, spacing: float = CLEARANCE_SAMPLE_M) -> np.ndarray:
    """Indices of the TCP positions ``p`` (K × 3) about ``spacing`` of travel apart (ends included)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    marks = np.searchsorted(s, np.arange(0.0, s[-1], spacing))
    return np.unique(np.concatenate([marks, [len(p) - 1]]))


def motion_clearance(face: Face, q: np.ndarray, mould: MouldDistance, poses: np.ndarray | None = None):
    """The whole tool's clearance along joint samples ``q`` (face TCP from FK, or ``poses`` when
    the caller has them already): a free move may not touch the mould even with the working face
    (only a stroke's own path presses). Only the verdict is needed, so the figure is exact only
    where the tool touches."""
    poses = BatchKinematics(face.robot).tcp_poses(q) if poses is None else poses
    idx = _spaced(poses[:, :3, 3])
    return body_clearance(face.whole, poses[idx], mould, exact_m=0.0), idx


def _peak_tcp_speed(face: Face, q: np.ndarray, dt: float) -> tuple[float, np.ndarray]:
    """The faster of the face's TCP and the planning TCP (the stamp's roll axis) along ``q``, and
    the face TCP's poses (what the collision check of the move looks at)."""
    peak = 0.0
    face_poses = None
    for robot in {id(face.robot): face.robot, id(face.plan_robot): face.plan_robot}.values():
        poses = BatchKinematics(robot).tcp_poses(q)
        face_poses = poses if robot is face.robot else face_poses
        p = poses[:, :3, 3]
        peak = max(peak, float(np.max(np.linalg.norm(np.diff(p, axis=0), axis=1), initial=0.0)) / dt)
    return peak, face_poses


def _timed_legs(ws: Workspace, face: Face, legs: list[np.ndarray]) -> tuple[Trajectory, np.ndarray]:
    """Rest-to-rest moves through ``legs``, slowed uniformly until the recipe's free-move TCP cap holds
    (a joint move at a share of the joint limits can still swing a long tool's TCP past it), and
    the face TCP's poses along it."""
    dt, fraction = ws.ctx.dt, FREE_SPEED_FRACTION
    for _ in range(8):
        limits = face.robot.limits.scaled(fraction)
        traj = rest_to_rest(legs[0], legs[1], limits, dt)
        for a, b in zip(legs[1:-1], legs[2:]):
            traj = traj.then(rest_to_rest(a, b, limits, dt))
        peak, poses = _peak_tcp_speed(face, traj.q, dt)
        if peak <= FREE_CAP_MARGIN * ws.free_cap:
            return traj, poses
        fraction *= FREE_CAP_MARGIN * ws.free_cap / peak
    return traj, poses  # validation names the speed that is still over


class FreeMoveBlocked(PlanningError):
    """The stroke's path planned, but the arm cannot swing to its configuration without touching
    the mould: another arm configuration of the same path may do (see plan_stroke's ``branches``)."""


def free_move(ws: Workspace, face: Face, q_from: np.ndarray, q_to: np.ndarray, label: str) -> Trajectory:
    """A jerk-limited joint move that keeps the whole tool off the mould: direct if it can, else
    lifted LIFT_M at both ends first, else lifted to LIFT_M above the mould's top (over a dome)."""
    direct, poses = _timed_legs(ws, face, [q_from, q_to])
    if motion_clearance(face, direct.q, ws.mould, poses)[0].ok:
        return direct
    top = float(ws.ctx.mould.mesh.vertices[:, 2].max())
    clearance = None
    for lift_to in (lambda z: z + LIFT_M, lambda z: max(z + LIFT_M, top + LIFT_M)):
        legs = [q_from]
        for q in (q_from, q_to):
            T = face.robot.fk(q)
            T[2, 3] = lift_to(T[2, 3])
            try:
                legs.append(face.ik.solve(T, q))
            except PlanningError as exc:
                raise PlanningError(f"{label}: no lifted pose above the mould for the free move: {exc}") from exc
        legs.append(q_to)
        traj, poses = _timed_legs(ws, face, legs)
        clearance, idx = motion_clearance(face, traj.q, ws.mould, poses)
        if clearance.ok:
            return traj
    raise FreeMoveBlocked(
        f"{label}: the free move touches the mould with the tool even lifted "
        f"{LIFT_M * 1000:.0f} mm above its top ({clearance.min_distance_m * 1000:.1f} mm at "
        f"{np.round(clearance.point, 3).tolist()})"
    )


def plan_stroke(
    ws: Workspace,
    face: Face,
    path: ToolPath,
    q_now: np.ndarray,
    *,
    feature_id: str,
    label: str,
    depth_m: float,
    contact_speed: float,
    branches: int = 1,
) -> Stroke:
    """IK, timing and validation of ``path`` (planning-TCP poses in base, pressed already), the free move
    to it from ``q_now``, the collision check of the tool body along both and the force check of the face.

    The path is planned on the first arm configuration that IK reaches along it (the one nearest the
    arm's state first); with ``branches`` > 1, when the free move to it touches the mould, on up to
    that many configurations. Skills ask for more only once every holding of the tool has failed
    (a far configuration means a long swing, which a laminator would make only when nothing else works)."""
    cap_speed = min(contact_speed, face.spec.limits.max_speed_m_s, COLLABORATIVE_TCP_SPEED_M_S)
    face_poses = path.T @ np.linalg.inv(face.T_tcp_plan)
    contact = path.kind == CONTACT
    prediction = face_contact(face.geometry, face_poses[contact], ws.mould, face.stiffness)
    cap_force = force_cap(face.spec)
    if prediction.peak_force_n > cap_force:
        k = int(np.argmax(prediction.force_n))
        raise PlanningError(
            f"{label}: predicted pressing force {prediction.peak_force_n:.1f} N exceeds the cap {cap_force:.0f} N of {face.spec.name}",
            index=int(np.flatnonzero(contact)[k]),
            position=tuple(face_poses[contact][k][:3, 3]),
        )
    clearance = body_clearance(face.geometry, face_poses, ws.mould)
    if not clearance.ok:
        raise PlanningError(
            f"{label}: the tool body ({face.geometry.name}) would enter the mould by "
            f"{-clearance.min_distance_m * 1000:.1f} mm at {np.round(clearance.point, 4).tolist()}",
            index=clearance.pose_index,
        )
    planned = move = None
    tried: list[np.ndarray] = []
    move_error = error = None
    for seed in ik_seeds(ws.ctx.q_start, q_now, face.plan_robot, path.T[0]):
        try:
            candidate = plan_tool_path(
                face.plan_robot,
                path,
                seed,
                contact_speed=cap_speed,
                approach_speed=min(APPROACH_TCP_SPEED_M_S, cap_speed * 2),
                dt=ws.ctx.dt,
                ik=face.plan_ik,
            )
        except PlanningError as exc:
            error = exc
            continue
        q0 = candidate.trajectory.q[0]
        if any(np.abs(q0 - b).max() < BRANCH_APART_RAD for b in tried):
            continue  # the same arm configuration as one whose free move failed
        tried.append(q0)
        try:
            move = free_move(ws, face, q_now, q0, label)
            planned = candidate
            break
        except PlanningError as exc:
            # the path planned on a configuration the arm cannot swing to without touching the
            # mould (the seed nearest it had failed along the path): another configuration may do
            move_error = move_error or exc
            if len(tried) >= branches:
                break
    if planned is None:
        if move_error is not None:
            raise move_error
        raise PlanningError(f"{label}: {error}") from error
    from drapecell.core.progress import stroke_planned  # the progress bars' stroke count

    stroke = _joined(ws, face, move, planned.trajectory, planned.tcp_speed_limit, path, label)
    stroke_planned()
    return Stroke(
        feature_id,
        face,
        stroke.trajectory,
        stroke.contact,
        path,
        depth_m,
        prediction.force_n,
        clearance.min_distance_m,
        stroke.validation,
        label,
        PlannedTouch(prediction.touched_points()),
    )


def _joined(ws: Workspace, face: Face, move: Trajectory, stroke_traj: Trajectory, tcp_speed_limit: np.ndarray, path: ToolPath, label: str):
    """The free move followed by the stroke's own trajectory, validated: a Stroke-like record of
    (trajectory, contact slice, validation) that ``plan_stroke`` and ``relink`` complete."""
    # the free move is slower than the limits, the stroke keeps within them: the joined trajectory
    # declares the arm's limits, which both parts hold (the driver checks against what it declares)
    traj = dataclasses.replace(move.then(stroke_traj), limits=stroke_traj.limits)
    start = move.samples - 1
    caps = np.concatenate([np.full(start, ws.free_cap), tcp_speed_limit])
    checks = {"tcp_speed_limit": caps, "reference_path": path.T, "reference_samples": slice(start, traj.samples)}
    report = validate_trajectory(traj, face.plan_robot.limits, robot=face.plan_robot, **checks)
    if not report.ok:
        raise PlanningError(f"{label}: the stroke with its free move fails validation: {report.first_failure()}")
    # a path planned for another point than the face's TCP (the stamp's roll axis) is validated
    # there (``drapecell plan`` re-checks it at that TCP too); the face centre itself, no farther
    # than R from the rolling axis, moves at most twice as fast as the axis: that bound is checked too
    validation = dict(checks)
    if not np.allclose(face.T_tcp_plan, np.eye(4)):
        face_caps = np.concatenate([np.full(start, ws.free_cap), 2.0 * tcp_speed_limit])
        at_face = validate_trajectory(traj, face.robot.limits, robot=face.robot, tcp_speed_limit=face_caps)
        if not at_face.ok:
            raise PlanningError(f"{label}: the face's own TCP moves too fast: {at_face.first_failure()}")
    return _Joined(traj, slice(start, traj.samples), validation)


@dataclass
class _Joined:
    trajectory: Trajectory
    contact: slice
    validation: dict


def stroke_part(stroke: Stroke) -> Trajectory:
    """The stroke's own trajectory (approach, contact, retract), without the free move to it."""
    t, k = stroke.trajectory, stroke.contact.start
    actions = [{**a, "at": a["at"] - k} for a in t.actions if a["at"] >= k]
    return Trajectory(t.joint_names, t.dt, t.q[k:], t.dq[k:], t.ddq[k:], t.limits, actions=actions)


def relink(ws: Workspace, stroke: Stroke, q_from: np.ndarray) -> Stroke:
    """``stroke`` reached from ``q_from`` instead of where it was planned from: a new free move to
    its first pose, the same path, validated again. Raises PlanningError (FreeMoveBlocked when the
    swing would touch the mould) when it cannot be reached so; the caller then plans it afresh.

    This is what lets features be planned apart (each from the step's start pose, in parallel)
    and joined in order afterwards: everything of a stroke but its free move is independent of
    where the arm comes from."""
    part = stroke_part(stroke)
    move = free_move(ws, stroke.face, np.asarray(q_from, dtype=float), part.q[0], stroke.label)
    caps = np.asarray(stroke.validation["tcp_speed_limit"])[stroke.contact.start :]
    joined = _joined(ws, stroke.face, move, part, caps, stroke.path, stroke.label)
    return dataclasses.replace(stroke, trajectory=joined.trajectory, contact=joined.contact, validation=joined.validation)


def first_holding(attempt, holdings: list, name) -> Stroke:
    """``attempt(*holding)``'s stroke for the first holding of the tool that plans; then, for the
    holdings whose only problem was the free move, the same with other arm configurations
    (``attempt(*holding, branches=FREE_MOVE_BRANCHES)``). Raises with every holding's reason."""
    errors, blocked = [], []
    for holding in holdings:
        try:
            return attempt(*holding)
        except FreeMoveBlocked as exc:
            blocked.append(holding)
            errors.append(f"{name(*holding)}: {exc}")
        except PlanningError as exc:
            errors.append(f"{name(*holding)}: {exc}")
    for holding in blocked:
        try:
            return attempt(*holding, branches=FREE_MOVE_BRANCHES)
        except PlanningError as exc:
            errors.append(f"{name(*holding)} on other arm configurations: {exc}")
    raise PlanningError("; ".join(errors))


def pressing_depth(ws: Workspace, face: Face, path_at_surface: ToolPath, force_n: float, label: str) -> float:
    """The depth that gives ``force_n`` at the middle contact point of an unpressed path (bounded by the caps)."""
    cap = force_cap(face.spec)
    if force_n > cap:
        raise PlanningError(f"{label}: asked for {force_n:.0f} N, more than the {cap:.0f} N cap of {face.spec.name}")
    if force_n < face.spec.limits.min_force_n:
        raise PlanningError(
            f"{label}: asked for {force_n:.0f} N, less than the {face.spec.limits.min_force_n:.0f} N "
            f"{face.spec.name} needs to consolidate the ply"
        )
    contact = np.flatnonzero(path_at_surface.kind == CONTACT)
    T = path_at_surface.T[contact[len(contact) // 2]] @ np.linalg.inv(face.T_tcp_plan)
    try:
        return depth_for_force(face.geometry, T, T[:3, 2], ws.mould, face.stiffness, force_n)
    except ValueError as exc:
        raise PlanningError(f"{label}: {exc}", position=tuple(T[:3, 3])) from exc


def regulate_depth(
    ws: Workspace, face: Face, path_at_surface: ToolPath, depth: float, force_n: float, iterations: int = 6, smoothing_points: int = 3
) -> ToolPath:
    """The unpressed path pressed in point by point so the predicted force stays near ``force_n``.

    A constant depth presses harder where the surface bulges under the face (over a crest) and
    less in a hollow; a force-controlled tool would follow. Starting from ``depth`` everywhere,
    each contact point's depth is scaled by (F_target / F)^(2/3) (a line contact's force grows
    about as depth^1.5) a few times and smoothed, within [0, MAX_PRESSING_DEPTH_M].
    """
    from drapecell.core.limits import MAX_PRESSING_DEPTH_M

    contact = np.flatnonzero(path_at_surface.kind == CONTACT)
    T0 = path_at_surface.T[contact] @ np.linalg.inv(face.T_tcp_plan)
    d = np.full(len(contact), depth)
    kernel = np.ones(smoothing_points) / smoothing_points
    pressed = PressedFace(face.geometry, T0, T0[:, :3, 2], ws.mould, face.stiffness)  # only what can press is looked at again
    for _ in range(iterations):
        f = pressed.forces(d)
        scale = np.where(f > 1e-6, (force_n / np.maximum(f, 1e-6)) ** (2.0 / 3.0), 1.5)
        # scaled about a floor below zero, so a point pressing too hard even at zero depth is lifted
        floor = -0.5 * depth
        d = np.clip(floor + (d - floor) * np.clip(scale, 0.3, 1.5), floor, MAX_PRESSING_DEPTH_M)
        d = np.convolve(np.pad(d, smoothing_points // 2, mode="edge"), kernel, mode="valid")
    T = path_at_surface.T.copy()
    T[contact, :3, 3] += d[:, None] * path_at_surface.T[contact, :3, 2]
    positions = T[:, :3, 3]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(positions, axis=0), axis=1))])
    return ToolPath(T, s, path_at_surface.stops.copy(), path_at_surface.kind.copy())


# --- the plan and its execution ---------------------------------------------------------
@dataclass
class ContactPlan(Plan):
    """A Plan whose trajectories are strokes; it keeps what execute needs to judge them."""

    strokes: list[Stroke] = field(default_factory=list)
    workspace: Any = None
    targets: dict[str, FeatureSamples] = field(default_factory=dict)  # the features this plan must cover
    assignments: dict[str, str] = field(default_factory=dict)  # feature id → face name


def planned_touch(ws: Workspace, strokes: list[Stroke]) -> np.ndarray:
    """Every mould point the strokes' planned contact presses within the pressing tolerance (N × 3).

    Each stroke's are those its contact check found when it was planned (kept with it), or, for a
    stroke that has none (one loaded from a plan file), computed from its path and kept."""
    touched = []
    for s in strokes:
        if s.touched is None:
            contact = s.face_poses[s.path.kind == CONTACT]
            s.touched = PlannedTouch(face_contact(s.face.geometry, contact, ws.mould, s.face.stiffness).touched_points())
        touched.append(s.touched.points)
    return np.vstack(touched) if touched else np.zeros((0, 3))


def make_plan(
    skill: str, ws: Workspace, strokes: list[Stroke], targets: dict[str, FeatureSamples], summary: str, metrics: dict | None = None
) -> ContactPlan:
    """The plan of ``strokes``, with the planned coverage of every target in its metrics.

    A feature counts as pressed wherever any of the plan's strokes presses it: the roller in a
    fillet lays the ply on the first millimetres of the plate beside it as well (a detected area
    can reach into the fillet's foot, where no stamp can press without pressing into the fillet).
    """
    tool = strokes[0].face.tool if strokes else None
    everywhere = planned_touch(ws, strokes)
    planned = {fid: coverage(samples, everywhere).fraction for fid, samples in targets.items()}
    forces = [float(s.planned_force_n.max()) for s in strokes if s.planned_force_n.size]
    plan_metrics = {
        "strokes": len(strokes),
        "planned_coverage": planned,
        "planned_peak_force_n": max(forces) if forces else 0.0,
        "min_body_clearance_m": min((s.clearance_m for s in strokes), default=None),
        "faces": sorted({s.face.spec.name for s in strokes}),
        **(metrics or {}),
    }
    return ContactPlan(
        skill,
        ws.ctx.cobot,
        [s.trajectory for s in strokes],
        summary,
        tool_paths=[s.face_poses for s in strokes],
        metrics=plan_metrics,
        tool=tool.name if tool is not None else None,
        validation=[s.validation for s in strokes],
        tcps=[s.tcp_from_flange for s in strokes],
        strokes=strokes,
        workspace=ws,
        targets=targets,
        assignments=face_names(strokes),
    )


def face_names(strokes: list[Stroke]) -> dict[str, str]:
    """Feature id → the faces that pressed it, in the order they first did ("combined.stamp + combined.roller")."""
    names: dict[str, list[str]] = {}
    for s in strokes:
        used = names.setdefault(s.feature_id, [])
        if s.face.spec.name not in used:
            used.append(s.face.spec.name)
    return {fid: " + ".join(used) for fid, used in names.items()}
