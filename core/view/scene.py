"""The cell's picture in rerun: one set of entity paths, logged the same way live and in replay.

Everything is in the cell's ``world`` frame (the arm's ``base`` frame, z up), in metres, on one
timeline ``time`` (the senders' clocks, UNIX seconds), so a live view, a replay of a run record
and an exported ``.rrd`` show the same thing at the same instants:

- ``world/arm/<link>``: the URDF's link meshes (its STL collision meshes: rerun does not read
  the visual COLLADA files), posed at every state message
- ``world/tcp`` (the TCP now) and ``world/executed/<n>`` (the executed TCP path, one strip per second)
- ``world/mould``: the recipe's mould mesh
- ``world/plan/step<i>/...``: each step's planned TCP paths (from its joint trajectories) and tool paths
- ``world/people/<sensor>``: the points of every person a detector reports
- ``world/zones/protective`` and ``world/zones/reduced``: the separation the monitor asks for, as
  capsules round the arm's skeleton
- ``world/coverage/step<i>/<feature>``: each contact step's feature samples, green where the
  executed motion covered them and red where it missed, drawn when the step's coverage is judged
- ``world/grid/<name>/cups`` and ``world/grid/<name>/strokes``: a grid tool's cups (blue: suction
  on) and its actuators as arrows from pivot to cup, posed by the arm's flange and the grid's strokes
- ``world/camera/<name>``: a depth camera's point cloud; ``safety/*``: the verdict as time series
- ``events``: the run's events as a text log
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..limits import ROBOT_BODY_RADIUS_M

ZONE_CODES = {"clear": 0, "reduced": 1, "protective": 2}
ZONE_COLOURS = {"protective": (220, 40, 40, 60), "reduced": (240, 180, 30, 40)}
EXECUTED_STRIP_S = 1.0  # the executed TCP path is logged in strips this long (each its own entity: no O(n²) re-logging)
ZONE_PERIOD_S = 0.04  # zones are redrawn at most this often [s] (the heartbeat comes at 100 Hz)
COVERAGE_COLOURS = {True: (30, 180, 60), False: (220, 30, 30)}  # a feature sample covered / missed
SUCTION_COLOURS = {True: (40, 120, 255), False: (150, 150, 150)}  # a cup holding / not holding
VIEW_DISTANCE_M = 1.8  # the 3D view's eye from the mould's centre, before its size is added (about a UR10's reach and more) [m]


def _rr():
    import rerun as rr

    return rr


class ArmModel:
    """The arm's links as meshes and the forward kinematics that poses them (pinocchio)."""

    def __init__(self, robot: str) -> None:
        import pinocchio as pin

        from ..robot import load_robot, robots_share_dir

        self._pin = pin
        self.robot = robot
        self.kinematics = load_robot(robot)
        self._geometry = pin.buildGeomFromUrdf(
            self.kinematics.model, str(self.kinematics.urdf), pin.GeometryType.COLLISION, package_dirs=[str(robots_share_dir())]
        )
        self._geometry_data = self._geometry.createData()
        self._data = self.kinematics.model.createData()
        self.links = [g for g in self._geometry.geometryObjects if str(g.meshPath).endswith(".stl")]
        self._index = {g.name: i for i, g in enumerate(self._geometry.geometryObjects)}
        self._T_base_world = np.linalg.inv(self.kinematics.T_world_base)

    def link_names(self) -> list[str]:
        return [g.name for g in self.links]

    def link_poses(self, q) -> list[np.ndarray]:
        """4 × 4 pose in ``world`` (= base) of each link mesh at joints ``q`` [rad]."""
        pin = self._pin
        pin.forwardKinematics(self.kinematics.model, self._data, np.asarray(q, dtype=float))
        pin.updateGeometryPlacements(self.kinematics.model, self._data, self._geometry, self._geometry_data)
        return [self._T_base_world @ self._geometry_data.oMg[self._index[g.name]].homogeneous for g in self.links]


def _quaternions(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (… × 3 × 3) → quaternions (x, y, z, w), one scipy call for the batch."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(np.asarray(R).reshape(-1, 3, 3)).as_quat()


def _z_to(directions: np.ndarray) -> np.ndarray:
    """Quaternions (x, y, z, w) turning +z onto each row of ``directions`` (the shortest rotation)."""
    d = np.asarray(directions, dtype=float)
    d = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-12)
    # half-way vector between z and d: q = (z × h, z · h) with h = normalised (z + d)
    h = d + np.array([0.0, 0.0, 1.0])
    n = np.linalg.norm(h, axis=1, keepdims=True)
    flipped = n[:, 0] < 1e-12  # d = -z: half a turn about x
    h = np.where(flipped[:, None], np.array([1.0, 0.0, 0.0]), h / np.maximum(n, 1e-12))
    xyz = np.column_stack([-h[:, 1], h[:, 0], np.zeros(len(h))])  # z × h
    w = h[:, 2]
    return np.column_stack([xyz, w])


@dataclass
class CellPicture:
    """Logs a cell's state into one rerun recording stream. Not thread-safe: callers serialise."""

    rec: object  # rerun.RecordingStream
    robot: str = "ur10"
    reduced_margin_m: float | None = None  # S_p at nominal speed + the reduced-zone margin [m]; None: no reduced zone
    _arm: ArmModel | None = None
    _last_q: dict[str, np.ndarray] = field(default_factory=dict)
    _strips: dict[str, list] = field(default_factory=dict)
    _last_zone_t: float = -np.inf
    _zone: str = ""

    def __post_init__(self) -> None:
        rr = _rr()
        self._arm = ArmModel(self.robot)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.send_layout()

    def send_layout(self, look_at: np.ndarray | None = None, extent_m: float = 0.0) -> None:
        """The viewer's layout: the cell in 3D taking most of the window, the safety verdict's
        time series and the events beside it. Left to itself rerun tiles one small view per kind
        of data, and its 3D view frames everything logged, the separation zones' metre-wide
        capsules included, so the arm and the mould come out a few pixels tall. With ``look_at``
        (the mould's centre, base frame [m]) the 3D view's eye is set behind and above the arm's
        base looking at it, ``VIEW_DISTANCE_M`` plus 1.5 × ``extent_m`` (the mould's diagonal) away."""
        import rerun.blueprint as rrb

        eye = None
        if look_at is not None:
            target = np.asarray(look_at, dtype=float)
            away = np.array([0.9, -1.0, 0.8]) / np.linalg.norm([0.9, -1.0, 0.8])
            distance = VIEW_DISTANCE_M + 1.5 * extent_m
            eye = rrb.archetypes.EyeControls3D(position=target + distance * away, look_target=target, eye_up=[0.0, 0.0, 1.0])
        layout = rrb.Blueprint(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="/world", name="cell", eye_controls=eye),
                rrb.Vertical(rrb.TimeSeriesView(origin="/safety", name="safety verdict"), rrb.TextLogView(origin="/events", name="events")),
                column_shares=[3, 1],
            )
        )
        self.rec.send_blueprint(layout)

    def _time(self, t: float) -> None:
        self.rec.set_time("time", timestamp=float(t))

    # --- static things ---------------------------------------------------------------------
    def log_arm_meshes(self, device: str) -> None:
        rr = _rr()
        for g in self._arm.links:
            self.rec.log(f"world/{device}/{g.name}", rr.Asset3D(path=str(g.meshPath), albedo_factor=(150, 160, 175, 255)), static=True)

    def log_mould(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        rr = _rr()
        self.rec.log(
            "world/mould",
            rr.Mesh3D(
                vertex_positions=np.asarray(vertices, dtype=np.float32),
                triangle_indices=np.asarray(faces, dtype=np.uint32),
                albedo_factor=(90, 110, 140, 255),
            ),
            static=True,
        )
        v = np.asarray(vertices, dtype=float)
        if len(v):
            lo, hi = v.min(axis=0), v.max(axis=0)
            self.send_layout((lo + hi) / 2, float(np.linalg.norm(hi - lo)))

    # --- the arm ---------------------------------------------------------------------------
    def log_states(self, device: str, t, q, tcp) -> None:
        """State messages (N of them, in time order): every link's transform, the TCP, and the
        executed path, sent as columns (one call per link for the whole batch)."""
        rr = _rr()
        t = np.asarray(t, dtype=float)
        q = np.atleast_2d(np.asarray(q, dtype=float))
        tcp = np.atleast_2d(np.asarray(tcp, dtype=float))[:, :3]
        if not len(t):
            return
        if device not in self._last_q:  # the first state of this arm: its meshes, once
            self.log_arm_meshes(device)
        self._last_q[device] = q[-1]
        poses = np.array([self._arm.link_poses(row) for row in q])  # N × links × 4 × 4
        index = [rr.TimeColumn("time", timestamp=t)]
        for k, g in enumerate(self._arm.links):
            self.rec.send_columns(
                f"world/{device}/{g.name}",
                indexes=index,
                columns=rr.Transform3D.columns(translation=poses[:, k, :3, 3], quaternion=_quaternions(poses[:, k, :3, :3])),
            )
        self.rec.send_columns("world/tcp", indexes=index, columns=rr.Points3D.columns(positions=tcp))
        strip = self._strips.setdefault(device, [])
        for time_s, point in zip(t, tcp):
            strip.append((float(time_s), point))
            if time_s - strip[0][0] >= EXECUTED_STRIP_S:
                self._flush_strip(device)

    def _flush_strip(self, device: str) -> None:
        rr = _rr()
        strip = self._strips.get(device) or []
        if len(strip) < 2:
            return
        t0 = strip[0][0]
        self._time(strip[-1][0])
        self.rec.log(
            f"world/executed/{device}_{int(round(t0 * 1000))}",
            rr.LineStrips3D([np.array([p for _, p in strip])], radii=0.003, colors=(20, 200, 255)),
        )
        self._strips[device] = strip[-1:]  # the next strip starts where this one ends

    def finish(self) -> None:
        for device in list(self._strips):
            self._flush_strip(device)

    # --- plans -----------------------------------------------------------------------------
    def log_plan(self, t: float, index: int, skill: str, tcp_paths: list[np.ndarray], tool_paths: list[np.ndarray]) -> None:
        """Step ``index``'s planned TCP paths (one per trajectory) and tool reference paths [m], at ``t``."""
        rr = _rr()
        self._time(t)
        if tcp_paths:
            self.rec.log(
                f"world/plan/step{index}/tcp",
                rr.LineStrips3D(
                    [np.asarray(p)[:, :3] for p in tcp_paths],
                    radii=0.002,
                    colors=(255, 140, 0),
                    labels=[f"step {index} ({skill})"] * len(tcp_paths),
                ),
            )
        if tool_paths:
            self.rec.log(
                f"world/plan/step{index}/tool",
                rr.LineStrips3D([np.asarray(p)[:, :3] for p in tool_paths], radii=0.002, colors=(240, 60, 200)),
            )

    def log_event(self, t: float, text: str, level: str = "INFO") -> None:
        rr = _rr()
        self._time(t)
        self.rec.log("events", rr.TextLog(text, level=level))

    # --- people and safety -----------------------------------------------------------------
    def log_people(self, t: float, sensor: str, points: np.ndarray, person_ids: list[str]) -> None:
        rr = _rr()
        self._time(t)
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        self.rec.log(
            f"world/people/{entity_name(sensor)}",
            rr.Points3D(points, radii=0.03, colors=(230, 30, 30), labels=list(person_ids) if len(points) else None),
        )

    def log_safety(self, t, zone, speed_scale, min_distance, separation_required, reasons=None, device: str = "arm") -> None:
        """Heartbeats (N of them, in time order): the verdict as time series (``safety/*``), a text
        line at every change of zone, and the zones round the arm where it stood (at most every
        ZONE_PERIOD_S)."""
        rr = _rr()
        t = np.asarray(t, dtype=float)
        if not len(t):
            return
        zone = [str(z) for z in zone]
        index = [rr.TimeColumn("time", timestamp=t)]
        self.rec.send_columns("safety/zone", indexes=index, columns=rr.Scalars.columns(scalars=[ZONE_CODES.get(z, -1) for z in zone]))
        self.rec.send_columns("safety/speed_scale", indexes=index, columns=rr.Scalars.columns(scalars=np.asarray(speed_scale, dtype=float)))
        self.rec.send_columns(
            "safety/separation_required", indexes=index, columns=rr.Scalars.columns(scalars=np.asarray(separation_required, dtype=float))
        )
        distance = np.array([np.nan if d is None else d for d in min_distance], dtype=float)
        seen = np.isfinite(distance)
        if seen.any():
            self.rec.send_columns(
                "safety/min_distance",
                indexes=[rr.TimeColumn("time", timestamp=t[seen])],
                columns=rr.Scalars.columns(scalars=distance[seen]),
            )
        for k, z in enumerate(zone):
            if z != self._zone:
                reason = reasons[k] if reasons is not None else ""
                self._time(t[k])
                self.rec.log(
                    "events", rr.TextLog(f"safety: {z}{' — ' + reason if reason else ''}", level="WARN" if z != "clear" else "INFO")
                )
                self._zone = z
        for k in range(len(t)):
            if t[k] - self._last_zone_t >= ZONE_PERIOD_S and device in self._last_q:
                self.log_zones(t[k], self._last_q[device], float(separation_required[k]))

    def log_zones(self, t: float, q, separation_required: float) -> None:
        """The protective zone (the separation the monitor asks for now) and the reduced zone (where
        the arm starts to slow) as capsules round the arm's skeleton at joints ``q``."""
        rr = _rr()
        self._last_zone_t = t
        self._time(t)
        skeleton = self._arm.kinematics.body_points(q)
        a, b = skeleton[:-1], skeleton[1:]
        lengths = np.linalg.norm(b - a, axis=1)
        keep = lengths > 1e-6
        a, b, lengths = a[keep], b[keep], lengths[keep]
        quats = _z_to(b - a)
        radius = ROBOT_BODY_RADIUS_M + float(separation_required)
        self.rec.log(
            "world/zones/protective",
            rr.Capsules3D(
                lengths=lengths, radii=np.full(len(a), radius), translations=a, quaternions=quats, colors=ZONE_COLOURS["protective"]
            ),
        )
        if self.reduced_margin_m is not None:
            self.rec.log(
                "world/zones/reduced",
                rr.Capsules3D(
                    lengths=lengths,
                    radii=np.full(len(a), ROBOT_BODY_RADIUS_M + self.reduced_margin_m),
                    translations=a,
                    quaternions=quats,
                    colors=ZONE_COLOURS["reduced"],
                ),
            )

    # --- coverage and the grid tool ------------------------------------------------------
    def log_coverage(self, t: float, index: int, features: list["FeatureCoverage"]) -> None:
        """Step ``index``'s coverage as judged at ``t``: each feature's samples coloured covered /
        missed, and one text line with every feature's share (never rounded up to 100 %)."""
        from ..plots import percent

        rr = _rr()
        self._time(t)
        for f in features:
            colours = np.where(np.asarray(f.covered, dtype=bool)[:, None], COVERAGE_COLOURS[True], COVERAGE_COLOURS[False])
            self.rec.log(f"world/coverage/step{index}/{entity_name(f.feature)}", rr.Points3D(f.points, colors=colours, radii=0.0015))
        if features:
            shares = ", ".join(f"{f.feature} {percent(f.fraction)}" for f in features)
            worst = min(f.fraction for f in features)
            self.rec.log("events", rr.TextLog(f"coverage step {index}: {shares}", level="INFO" if worst >= 1.0 else "WARN"))

    def log_grid(self, name: str, grid: "GridGeometry", t, T_base_flange, stroke, suction) -> None:
        """Grid tool ``name``'s states (N of them, in time order): its cups (coloured by suction)
        and actuators (pivot to cup) where the flange poses ``T_base_flange`` (N × 4 × 4) and the
        strokes (N × cups [m]) put them, sent as columns (two calls for the whole batch)."""
        rr = _rr()
        t = np.asarray(t, dtype=float)
        if not len(t):
            return
        cups, pivots = grid.posed(T_base_flange, stroke)  # N × cups × 3
        n, c = cups.shape[:2]
        held = np.asarray(suction, dtype=bool).reshape(n * c)
        colours = np.where(held[:, None], SUCTION_COLOURS[True], SUCTION_COLOURS[False]).astype(np.uint8)
        index = [rr.TimeColumn("time", timestamp=t)]
        self.rec.send_columns(
            f"world/grid/{name}/cups",
            indexes=index,
            columns=rr.Points3D.columns(positions=cups.reshape(-1, 3), colors=colours, radii=np.full(n * c, grid.cup_radius_m)).partition(
                [c] * n
            ),
        )
        # as arrows from pivot to cup: rerun takes them as two flat arrays (strips: one array per strip, 25× slower)
        self.rec.send_columns(
            f"world/grid/{name}/strokes",
            indexes=index,
            columns=rr.Arrows3D.columns(
                origins=pivots.reshape(-1, 3),
                vectors=(cups - pivots).reshape(-1, 3),
                radii=np.full(n * c, 0.004),
                colors=np.tile([120, 120, 130], (n * c, 1)).astype(np.uint8),
            ).partition([c] * n),
        )

    # --- cameras ---------------------------------------------------------------------------
    def log_depth_cloud(
        self,
        t: float,
        name: str,
        color: np.ndarray,
        depth: np.ndarray,
        depth_scale: float,
        intrinsics: tuple[float, float, float, float],
        T_world_camera: np.ndarray,
        stride: int = 4,
    ) -> None:
        """A depth frame deprojected into ``world`` (every ``stride``-th pixel), coloured by its colour frame."""
        rr = _rr()
        self._time(t)
        fx, fy, cx, cy = intrinsics
        z = depth[::stride, ::stride].astype(float) * depth_scale
        v, u = np.mgrid[0 : depth.shape[0] : stride, 0 : depth.shape[1] : stride]
        valid = z > 0
        x = (u[valid] - cx) / fx * z[valid]
        y = (v[valid] - cy) / fy * z[valid]
        camera_points = np.column_stack([x, y, z[valid]])
        T = np.asarray(T_world_camera, dtype=float)
        world_points = camera_points @ T[:3, :3].T + T[:3, 3]
        colours = color[::stride, ::stride][valid]
        self.rec.log(f"world/camera/{name}", rr.Points3D(world_points, colors=colours, radii=0.004))


def entity_name(text: str) -> str:
    """``text`` as one entity path part (letters, digits, ``_`` and ``-``)."""
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in str(text)) or "_"


@dataclass(frozen=True)
class FeatureCoverage:
    """One feature's coverage as a run record keeps it: samples (N × 3 [m] in world), covered
    flags (N) and the weighted share covered."""

    feature: str
    points: np.ndarray
    covered: np.ndarray
    fraction: float


def coverage_from_record(run_dir: Path, index: int) -> list[FeatureCoverage]:
    """Step ``index``'s coverage from ``coverage_step<index>.npz``; [] when the step has none."""
    path = Path(run_dir) / f"coverage_step{index}.npz"
    if not path.is_file():
        return []
    with np.load(path, allow_pickle=False) as data:
        features, k = [], 0
        while f"feature{k}" in data.files:
            features.append(FeatureCoverage(str(data[f"feature{k}"]), data[f"points{k}"], data[f"covered{k}"], float(data[f"fraction{k}"])))
            k += 1
    return features


@dataclass(frozen=True)
class GridGeometry:
    """A suction grid as the run record's ``tool.json`` describes it: cup centres in the TCP frame
    (retracted, row-major [m]) and the flange→TCP transform. The actuators are drawn along the
    tool's z axis: the driver streams strokes only, and their passive tilt is not measured."""

    cups_tcp: np.ndarray
    T_flange_tcp: np.ndarray
    cup_radius_m: float

    def posed(self, T_base_flange: np.ndarray, stroke) -> tuple[np.ndarray, np.ndarray]:
        """(cup centres, actuator pivots), … × cups × 3 [m] in world, for flange poses (… × 4 × 4)
        and strokes (… × cups [m]): a cup hangs ``pivot_length + stroke`` below its pivot."""
        from ..draping.tool_kinematics import CupLayout, cup_positions

        layout = CupLayout(self.cups_tcp)
        T = np.asarray(T_base_flange, dtype=float) @ self.T_flange_tcp
        cups = cup_positions(layout, T, stroke, np.array([0.0, 0.0, 1.0]))  # along the tool's z
        pivots = np.einsum("...ij,cj->...ci", T[..., :3, :3], layout.pivots) + T[..., None, :3, 3]
        return cups, pivots


def grid_from_record(run_dir: Path) -> GridGeometry | None:
    """The mounted grid tool from the record's ``tool.json``; None for any other tool, or none."""
    import json

    try:
        tool = json.loads((Path(run_dir) / "tool.json").read_text(encoding="utf-8"))
        cups = np.asarray(tool["cups_tcp"], dtype=float).reshape(-1, 3)
        T = np.asarray(tool["tcp_from_flange"], dtype=float).reshape(4, 4)
        return GridGeometry(cups, T, 0.5 * float(tool.get("cup_diameter_m", 0.06)))
    except (OSError, ValueError, KeyError, TypeError):
        return None


def reduced_margin(ssm_overrides: dict | None) -> float:
    """S_p at nominal speed plus the reduced-zone margin [m]: beyond it the monitor says clear."""
    from ..safety.ssm import separation_required, tuned

    p = tuned(**(ssm_overrides or {}))
    return separation_required(p, p.nominal_tcp_speed_m_s) + p.reduced_zone_margin_m


def mould_from_record(run_dir: Path):
    """The recipe's mould (vertices, faces in world [m]) as the record's recipe places it; the mesh
    path is resolved against the directory of the recipe file that was run. None without a mould or
    when its file is gone."""
    import json

    from ruamel.yaml import YAML

    from ..errors import DrapecellError
    from ..geometry.mesh import load_mesh
    from ..robot import pose_from_xyz_rpy
    from ..units import deg_to_rad

    run_dir = Path(run_dir)
    try:
        raw = YAML(typ="safe").load((run_dir / "recipe.yaml").read_text(encoding="utf-8"))
        first = json.loads((run_dir / "events.jsonl").read_text(encoding="utf-8").splitlines()[0])
    except (OSError, ValueError, IndexError):
        return None
    mould = raw.get("mould") if isinstance(raw, dict) else None
    if not isinstance(mould, dict) or "mesh" not in mould:
        return None
    path = Path(mould["mesh"])
    if not path.is_absolute():
        path = Path(first.get("recipe", run_dir / "recipe.yaml")).parent / path
    pose = mould.get("pose") or {}
    T = pose_from_xyz_rpy(pose.get("position", [0, 0, 0]), deg_to_rad(pose.get("rpy_deg", [0, 0, 0])))
    try:
        mesh = load_mesh(
            path,
            units=mould.get("units", "m"),
            pose=T,
            flip=bool(mould.get("flip", False)),
            drape_side=mould.get("drape_side"),  # a solid CAD mould: the skin the recipe drapes
            drape_within_deg=mould.get("drape_within_deg"),
        )
    except (DrapecellError, OSError, ValueError):  # a moved or changed mesh: the picture goes on without it
        return None
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)
