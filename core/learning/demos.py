"""Expert demonstrations: a model of a laminator moving the real tools over a mould's features.

There are no recorded demonstrations in this project, so they are generated the way the RWTH
data was taken: a person holds a tool on its marker extension and works one feature per
recording — the squeegee along outside edges, the roller along inside edges, the stamp over
areas (the tool kinds the RWTH paper names for each) — filmed from above at 30 fps. The model has
a person's variability: stroke speed, how hard they press (depth into the surface and tilt),
which feature and where along it they start, in which direction and lane order, pauses and
hesitations, and hand tremor (8–12 Hz physiological tremor plus a slow wander). With a
:class:`~.people.Person` these are that person's habits, the same over their recordings, so two
people's recordings of one mould differ the way two laminators' do. Every frame carries the true
flange and TCP poses.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..geometry.mesh import Mesh, load_mesh
from ..perception.camera_model import d455_color, d455_depth, look_at
from ..perception.render import RawFrame, Renderer
from ..perception.scene import ToolModel, mould_element, table_element, tool_model
from .people import Pause, Person, draw_pauses, hesitation_seconds, min_jerk, stroke_progress

MOULDS_DIR = Path(__file__).resolve().parents[2] / "examples" / "moulds"
FPS = 30.0
# The paper's split: three moulds to learn from, one never seen in training.
TRAIN_MOULDS = ("tray", "omega_stringer", "propeller_blade")
TEST_MOULD = "dome"
# Which tool kind the expert takes for each feature kind (RWTH section 3.1).
EXPERT_TOOL = {"outside": "squeegee", "inside": "roller", "flat": "stamp", "single_curved": "stamp", "double_curved": "stamp"}


@dataclass
class Feature:
    id: str
    kind: str  # outside | inside | flat | single_curved | double_curved
    points: np.ndarray  # edges: the polyline; areas: the centre (1 × 3) [m, mould frame]
    closed: bool = False
    area_m2: float = 0.0


def mould_features(name: str) -> list[Feature]:
    """The features of an example mould from its ``.truth.json`` (its construction, not a fit)."""
    truth = json.loads((MOULDS_DIR / f"{name}.truth.json").read_text())
    out = [
        Feature(f"{name}.edge{i}", e["kind"], np.asarray(e["polyline"], dtype=float), bool(e.get("closed")))
        for i, e in enumerate(truth["edges"])
    ]
    out += [
        Feature(f"{name}.area{i}", a["kind"], np.asarray(a["point"], dtype=float)[None, :], area_m2=a["area_m2"])
        for i, a in enumerate(truth["areas"])
    ]
    return out


def load_mould(name: str) -> Mesh:
    return load_mesh(MOULDS_DIR / f"{name}.ply")


class Surface:
    """Closest points and smoothed normals on a mould (face normals averaged over a few mm, so an
    edge's normal is the bisector of its two faces)."""

    def __init__(self, mesh: Mesh, smoothing_m: float = 0.012) -> None:
        import open3d as o3d
        from scipy.spatial import cKDTree

        self.mesh = mesh
        self.normals, self.areas = mesh.face_normals()
        self.centroids = mesh.vertices[mesh.faces].mean(axis=1)
        self.tree = cKDTree(self.centroids)
        self.smoothing_m = smoothing_m
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
        self._o3d = o3d

    def closest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points on the surface, unit normals) nearest to ``points`` (K × 3)."""
        q = self._o3d.core.Tensor(np.asarray(points, dtype=np.float32))
        on = self.scene.compute_closest_points(q)["points"].numpy().astype(np.float64)
        normals = np.zeros_like(on)
        for i, idx in enumerate(self.tree.query_ball_point(on, self.smoothing_m)):
            idx = idx or [int(self.tree.query(on[i])[1])]
            n = (self.normals[idx] * self.areas[idx, None]).sum(axis=0)
            normals[i] = n / max(np.linalg.norm(n), 1e-12)
        return on, normals

    def drop(self, xy: np.ndarray) -> np.ndarray:
        """Surface points straight below (x, y) rows (NaN where the mould is not)."""
        rays = np.zeros((len(xy), 6), dtype=np.float32)
        rays[:, :2], rays[:, 2], rays[:, 5] = xy, 2.0, -1.0
        t = self.scene.cast_rays(self._o3d.core.Tensor(rays))["t_hit"].numpy()
        out = np.column_stack([xy, 2.0 - t])
        out[~np.isfinite(t)] = np.nan
        return out


@dataclass
class Style:
    """One laminator's way of working one recording (drawn per recording; from a person's habits
    with :meth:`of_person`, or with no person behind it by :meth:`draw`)."""

    speed_m_s: float  # mean speed while moving along the stroke
    press_m: float  # how far the tool is pushed into the surface
    tilt_rad: float  # lean of the tool against the stroke direction
    tremor_m: float
    wander_m: float
    reverse: bool
    approach_s: float
    retract_s: float
    person: int = -1  # who (-1: nobody in particular)
    lane_order: str = "side"  # an area's raster: from one side, or "centre-out"
    raster_angle_rad: float | None = None  # an area's raster direction (None: drawn with the path)
    hesitation_m: float = 0.0  # forward and back this far at first contact ...
    hesitation_s: float = 0.0  # ... in this long (0: no hesitation)
    pauses: tuple[Pause, ...] = ()

    @classmethod
    def draw(cls, rng: np.random.Generator) -> "Style":
        """A style of nobody in particular: every choice afresh, no pauses or hesitation (the
        demonstrations before people had habits; builds with ``people`` 0 keep them)."""
        return cls(
            speed_m_s=rng.uniform(0.05, 0.15),
            press_m=rng.uniform(0.0, 0.002),
            tilt_rad=np.radians(rng.uniform(5.0, 25.0)),
            tremor_m=rng.uniform(0.0003, 0.001),
            wander_m=rng.uniform(0.001, 0.003),
            reverse=bool(rng.random() < 0.5),
            approach_s=rng.uniform(0.4, 0.8),
            retract_s=rng.uniform(0.3, 0.6),
        )

    @classmethod
    def of_person(cls, person: Person, duration_s: float, rng: np.random.Generator) -> "Style":
        """One recording of ``person`` lasting ``duration_s``: their habits with their own spread
        (speed log-normal by their spread, pressure ±20 %, lean ±3°, raster ±10°, descent and lift
        ±15 %), their pauses drawn for this stroke, a hesitation as often as they hesitate."""
        approach = person.approach_s * rng.uniform(0.85, 1.15)
        retract = person.retract_s * rng.uniform(0.85, 1.15)
        stroke_s = max(0.5, duration_s - approach - retract)
        hesitant = rng.random() < person.hesitation_share
        hesitation = person.hesitation_m * rng.uniform(0.7, 1.3) if hesitant else 0.0
        lead = hesitation_seconds(stroke_s) if hesitant else 0.0
        pauses = draw_pauses(person, stroke_s - lead, rng)
        while pauses and sum(p.seconds for p in pauses) > 0.4 * (stroke_s - lead):  # keep most of the stroke moving
            pauses = pauses[:-1]
        return cls(
            speed_m_s=float(person.speed_m_s * np.exp(rng.normal(0.0, person.speed_spread))),
            press_m=float(person.press_m * rng.uniform(0.8, 1.2)),
            tilt_rad=float(person.tilt_rad + np.radians(rng.uniform(-3.0, 3.0))),
            tremor_m=person.tremor_m,
            wander_m=person.wander_m,
            reverse=bool(rng.random() < person.reverse_share),
            approach_s=float(approach),
            retract_s=float(retract),
            person=person.id,
            lane_order=person.lane_order,
            raster_angle_rad=float(person.raster_angle_rad + np.radians(rng.uniform(-10.0, 10.0))),
            hesitation_m=float(hesitation),
            hesitation_s=float(lead),
            pauses=pauses,
        )

    @property
    def paused_s(self) -> float:
        return float(sum(p.seconds for p in self.pauses))

    def moving_s(self, stroke_s: float) -> float:
        """The time of a stroke of ``stroke_s`` spent moving along it (no hesitation, no pause)."""
        return stroke_s - self.paused_s - self.hesitation_s


def _resample(line: np.ndarray, spacing: float, closed: bool) -> np.ndarray:
    pts = np.vstack([line, line[:1]]) if closed else line
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    grid = np.arange(0.0, s[-1], spacing)
    return np.column_stack([np.interp(grid, s, pts[:, k]) for k in range(3)])


def stroke_path(
    feature: Feature,
    surface: Surface,
    tool: ToolModel,
    length_m: float,
    rng: np.random.Generator,
    reverse: bool,
    lane_order: str = "side",
    raster_angle_rad: float | None = None,
) -> np.ndarray:
    """The TCP's path on the surface (K × 3, about 2 mm apart) for one stroke of ``length_m``.

    An area is rastered in lanes across ``raster_angle_rad`` (drawn if None), lane after lane from
    one side (``lane_order`` "side") or from the middle lane outwards, alternating sides
    ("centre-out"); the stroke is the first ``length_m`` of that raster."""
    spacing = 0.002
    if feature.kind in ("inside", "outside"):
        line = _resample(feature.points, spacing, feature.closed)
        n = max(2, min(len(line), int(length_m / spacing)))
        start = int(rng.integers(0, len(line))) if feature.closed else int(rng.integers(0, max(1, len(line) - n)))
        idx = (start + np.arange(n)) % len(line) if feature.closed else np.arange(start, min(len(line), start + n))
        path = line[idx]
    else:  # an area: a boustrophedon raster round its centre, laid on the surface from above
        centre = feature.points[0]
        radius = 0.35 * np.sqrt(feature.area_m2)
        lane = 0.6 * 0.07
        angle = rng.uniform(0.0, np.pi) if raster_angle_rad is None else raster_angle_rad
        u, v = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
        rows = []
        offsets = np.arange(-radius + lane / 2, radius, lane)
        if lane_order == "centre-out":
            offsets = offsets[np.argsort(np.abs(offsets - offsets.mean()), kind="stable")]
        elif lane_order != "side":
            raise ValueError(f"lane_order {lane_order!r}: must be 'side' or 'centre-out'")
        for k, off in enumerate(offsets):
            half = np.sqrt(max(radius * radius - off * off, 0.0))
            a = np.arange(-half, half + 1e-9, spacing)
            a = a if k % 2 == 0 else a[::-1]
            rows.append(centre[:2] + np.outer(a, u) + off * v)
        xy = np.concatenate(rows)
        path = surface.drop(xy)
        path = path[np.isfinite(path[:, 2])]
        if len(path) < 2:
            path = np.vstack([centre, centre + [spacing, 0, 0]])
        path = path[: max(2, int(length_m / spacing))]
    if reverse:
        path = path[::-1]
    if len(path) > 2:  # even spacing across lane changes, then back onto the surface
        path = _resample(path, spacing, False)
    on, _ = surface.closest(path)
    return on


def _frames(path: np.ndarray, normals: np.ndarray, tilt: float) -> np.ndarray:
    """TCP rotations along a path: z into the surface, x along the stroke, leaning by ``tilt``."""
    d = np.gradient(path, axis=0)
    R = np.zeros((len(path), 3, 3))
    for i in range(len(path)):
        z = -normals[i]
        x = d[i] - np.dot(d[i], z) * z
        if np.linalg.norm(x) < 1e-9:
            x = np.cross(z, [0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.cross(z, [0.0, 1.0, 0.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        c, s = np.cos(tilt), np.sin(tilt)  # rotate about y: the top trails the motion
        R[i] = np.column_stack([x, y, z]) @ np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    return R


def _tremor(t: np.ndarray, style: Style, rng: np.random.Generator) -> np.ndarray:
    out = np.zeros((len(t), 3))
    for k in range(3):
        f1, f2 = rng.uniform(8.0, 12.0, 2)
        w = rng.uniform(0.5, 1.5)
        p = rng.uniform(0, 2 * np.pi, 3)
        out[:, k] = style.tremor_m * 0.5 * (
            np.sin(2 * np.pi * f1 * t + p[0]) + np.sin(2 * np.pi * f2 * t + p[1])
        ) + style.wander_m * np.sin(2 * np.pi * w * t + p[2])
    return out


@dataclass
class Demonstration:
    """One recording's plan: which mould, feature and tool, and the true poses per frame."""

    mould: str
    feature: Feature
    tool: ToolModel
    face: str  # the tool kind in use (a combined tool's face)
    style: Style
    t: np.ndarray  # [s], one per frame
    T_world_tcp: np.ndarray  # frames × 4 × 4
    T_world_flange: np.ndarray  # frames × 4 × 4
    T_world_mould: np.ndarray = field(default_factory=lambda: np.eye(4))


def plan_demonstration(
    mould: str,
    feature: Feature,
    surface: Surface,
    tools: dict[str, ToolModel],
    rng: np.random.Generator,
    n_frames: int = 90,
    combined_share: float = 0.15,
    person: Person | None = None,
) -> Demonstration:
    """The expert's motion for one recording of ``n_frames`` at 30 fps: approach, stroke, retract.

    ``person``: whose habits the recording has (:mod:`.people`); None: nobody's in particular
    (:meth:`Style.draw`)."""
    face = EXPERT_TOOL[feature.kind]
    tool = tools["combined"] if ("combined" in tools and rng.random() < combined_share) else tools[face]
    duration = n_frames / FPS
    style = Style.draw(rng) if person is None else Style.of_person(person, duration, rng)
    stroke_s = max(0.5, duration - style.approach_s - style.retract_s)
    length = style.speed_m_s * style.moving_s(stroke_s)
    path = stroke_path(feature, surface, tool, length, rng, style.reverse, style.lane_order, style.raster_angle_rad)
    _, normals = surface.closest(path)
    rot = _frames(path, normals, style.tilt_rad)
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_of_path = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.arange(n_frames) / FPS
    tremor = _tremor(t, style, rng)
    lift = 0.12
    T_tcp = np.zeros((n_frames, 4, 4))
    for i, ti in enumerate(t):
        if ti < style.approach_s:  # descend along the start normal onto the first point
            k, h = 0, lift * (1.0 - min_jerk(np.array(ti / style.approach_s)))
        elif ti < style.approach_s + stroke_s:
            s = stroke_progress(
                np.array(ti - style.approach_s), stroke_s, s_of_path[-1], style.hesitation_m, style.hesitation_s, style.pauses
            )
            k, h = int(np.clip(np.searchsorted(s_of_path, s), 0, len(path) - 1)), 0.0
        else:
            k, h = len(path) - 1, lift * min_jerk(np.array((ti - style.approach_s - stroke_s) / style.retract_s))
        pressed = h <= 1e-6
        p = path[k] + normals[k] * (h - (style.press_m if pressed else 0.0)) + tremor[i]
        T_tcp[i] = np.eye(4)
        T_tcp[i, :3, :3], T_tcp[i, :3, 3] = rot[k], p
    T_flange = T_tcp @ np.linalg.inv(tool.T_flange_tcp[face])
    return Demonstration(mould, feature, tool, face, style, t, T_tcp, T_flange)


def default_tools() -> dict[str, ToolModel]:
    """The built-in tool specs on their marker extensions (ids: squeegee 0, roller 1, stamp 2, combined 3)."""
    from drapecell.plugins.tools import combined, roller, squeegee, stamp

    return {spec.name: tool_model(spec) for spec in (squeegee(), roller(), stamp(), combined())}


def demo_renderer(mesh: Mesh, *, scale: float = 1.0, seed: int = 0, camera_height_m: float = 1.0) -> Renderer:
    """A camera straight above the mould's centre, as in the RWTH set-up (bird's-eye view)."""
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    c = (lo + hi) / 2.0
    T = look_at((c[0], c[1] - 0.05, hi[2] + camera_height_m), (c[0], c[1], lo[2]))
    return Renderer(
        [mould_element(mesh.vertices, mesh.faces), table_element(c[:2], (2.0, 1.6), lo[2] - 0.001)],
        T,
        depth_intrinsics=d455_depth(scale),
        color_intrinsics=d455_color(scale),
        seed=seed,
    )


def record(demo: Demonstration, renderer: Renderer) -> Iterator[RawFrame]:
    """Render the demonstration frame by frame (the offline 'recording')."""
    for i, ti in enumerate(demo.t):
        yield renderer.render([demo.tool.mesh.transformed(demo.T_world_flange[i])], float(ti))
