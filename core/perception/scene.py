"""What the sim camera sees: the mould on a table, hand-held or robot-held tools with their ArUco
marker, the robot as capsules, and an optional scripted person.

Tools are built from the real ``ToolSpec`` geometry (blade, roller, stamp, combined faces) in the
flange frame (+z towards the surface, TCP at ``tcp_from_flange``), with the extension the RWTH
laminators held: a rod rising back from the flange to a plate that carries an OpenCV 6 × 6-bit
ArUco marker (dictionary of 50) facing up, so a camera above identifies the tool and its pose.
The marker is geometry (one black or white quad per bit), so the renderer draws it exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .primitives import (
    LABEL_PERSON,
    LABEL_ROBOT,
    LABEL_STATIC,
    LABEL_TOOL,
    SceneMesh,
    box,
    capsule,
    cylinder,
    merge,
)

ARUCO_DICTIONARY = "DICT_6X6_50"
MARKER_IDS = {"squeegee": 0, "roller": 1, "stamp": 2, "combined": 3}  # tool name → marker id
MARKER_LENGTH_M = 0.07  # black square, border included
# marker plate centre in the flange frame: behind the head (−x) and above the flange (−z)
T_FLANGE_MARKER_XYZ = (-0.12, 0.0, -0.10)

TOOL_COLORS = {"squeegee": (0.15, 0.35, 0.8), "roller": (0.9, 0.45, 0.1), "stamp": (0.8, 0.15, 0.15)}
BODY_COLOR = (0.55, 0.55, 0.6)
MOULD_COLOR = (0.62, 0.6, 0.55)
TABLE_COLOR = (0.3, 0.32, 0.35)


def aruco_bits(marker_id: int) -> np.ndarray:
    """The marker's 8 × 8 cells (border included), 1 = white, from OpenCV's own dictionary."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))
    image = cv2.aruco.generateImageMarker(dictionary, marker_id, 8, borderBits=1)
    return (image > 127).astype(np.uint8)


def marker_plate(marker_id: int, length_m: float = MARKER_LENGTH_M, label: int = LABEL_TOOL) -> SceneMesh:
    """The marker in its own frame (x right, y up in the image, z out of the marker towards the
    viewer, centre at the origin), with a one-cell white quiet zone around it."""
    bits = np.pad(aruco_bits(marker_id), 1, constant_values=1)
    n = bits.shape[0]
    cell = length_m / (n - 2)
    half = n * cell / 2.0
    r, c = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    x0, y0 = -half + c.ravel() * cell, half - r.ravel() * cell
    quads = np.stack(
        [
            np.column_stack([x0, y0]),
            np.column_stack([x0 + cell, y0]),
            np.column_stack([x0 + cell, y0 - cell]),
            np.column_stack([x0, y0 - cell]),
        ],
        axis=1,
    )
    v = np.concatenate([quads.reshape(-1, 2), np.zeros((quads.size // 2, 1))], axis=1)
    base = 4 * np.arange(n * n)[:, None]
    f = np.concatenate([base + [0, 2, 1], base + [0, 3, 2]])
    shade = np.where(bits.ravel(), 0.95, 0.05)
    colors = np.repeat(np.concatenate([shade, shade])[:, None], 3, axis=1)
    plate = SceneMesh(v, f, colors, label)
    backing = box((n * cell, n * cell, 0.004), BODY_COLOR, _xyz(0, 0, -0.0025), label)
    return merge([plate, backing], label)


def _xyz(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def marker_pose_in_flange() -> np.ndarray:
    """T_flange_marker: the marker faces −z of the flange (up, when the tool points down)."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    T[:3, 3] = T_FLANGE_MARKER_XYZ
    return T


def marker_corners(length_m: float = MARKER_LENGTH_M) -> np.ndarray:
    """The marker's corners in its frame in ArUco order (top-left, top-right, bottom-right, bottom-left)."""
    h = length_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def _head(spec) -> SceneMesh:
    """The working head in the TCP frame (TCP at the contact, +z into the surface)."""
    kind = spec.kind
    color = TOOL_COLORS.get(kind, BODY_COLOR)
    if kind == "squeegee":
        return box((spec.blade_thickness_m * 3, spec.blade_width_m, 0.05), color, _xyz(0, 0, -0.025), LABEL_TOOL)
    if kind == "roller":
        r, w = spec.radius_m, spec.width_m
        roller = cylinder((0, -w / 2, -r), (0, w / 2, -r), r, color, label=LABEL_TOOL)
        fork = box((0.012, w + 0.012, 0.03), BODY_COLOR, _xyz(0, 0, -2 * r - 0.015), LABEL_TOOL)
        return merge([roller, fork], LABEL_TOOL)
    if kind == "stamp":
        return box((spec.length_m, spec.width_m, 0.03), color, _xyz(0, 0, -0.015), LABEL_TOOL)
    raise ValueError(f"no geometry for tool kind {kind!r}")


@dataclass
class ToolModel:
    """A tool as the camera sees it, in its flange frame, with where its TCP(s) and marker are."""

    name: str
    kind: str
    mesh: SceneMesh  # flange frame
    T_flange_tcp: dict[str, np.ndarray]  # working kind → TCP pose (one entry unless combined)
    marker_id: int
    T_flange_marker: np.ndarray = field(default_factory=marker_pose_in_flange)
    marker_length_m: float = MARKER_LENGTH_M


def tool_model(spec, marker_id: int | None = None) -> ToolModel:
    """The mesh of a ``ToolSpec`` (squeegee, roller, stamp or combined) on its marker extension."""
    faces = list(spec.faces) if spec.kind == "combined" else [spec]
    parts, tcps = [], {}
    for face in faces:
        T = np.asarray(face.tcp_from_flange, dtype=float)
        tcps[face.kind] = T
        parts.append(_head(face).transformed(T))
        top = T[:3, 3] - T[:3, 2] * 0.045  # where the head's body ends, towards the flange
        parts.append(cylinder((T[0, 3], T[1, 3], 0.0), top, 0.012, BODY_COLOR, label=LABEL_TOOL))
    parts.append(box((0.06, 0.06, 0.02), BODY_COLOR, _xyz(0, 0, -0.01), LABEL_TOOL))  # the grip
    T_marker = marker_pose_in_flange()
    parts.append(cylinder((0.0, 0.0, 0.0), T_marker[:3, 3] + (0, 0, 0.004), 0.008, BODY_COLOR, label=LABEL_TOOL))
    parts.append(marker_plate(MARKER_IDS.get(spec.name, 0) if marker_id is None else marker_id).transformed(T_marker))
    mid = MARKER_IDS.get(spec.name, 0) if marker_id is None else marker_id
    return ToolModel(spec.name, spec.kind, merge(parts, LABEL_TOOL), tcps, mid, T_marker)


def mould_element(vertices: np.ndarray, faces: np.ndarray, T_world_mould: np.ndarray | None = None) -> SceneMesh:
    mesh = SceneMesh(np.asarray(vertices, dtype=float), np.asarray(faces), np.tile(MOULD_COLOR, (len(faces), 1)), LABEL_STATIC)
    return mesh.transformed(T_world_mould) if T_world_mould is not None else mesh


def table_element(center_xy=(0.0, 0.0), size_xy=(2.0, 1.6), top_z: float = -0.001) -> SceneMesh:
    """The table top the mould stands on (so depth behind the mould is real, not missing)."""
    return box((size_xy[0], size_xy[1], 0.04), TABLE_COLOR, _xyz(center_xy[0], center_xy[1], top_z - 0.02))


# ---------------------------------------------------------------------------------------------
# people and robots
# ---------------------------------------------------------------------------------------------


@dataclass
class ScriptedPerson:
    """A person as capsules (legs, torso, head, arms) walking along ``waypoints`` — rows of
    (t [s], x [m], y [m]) in world — and reaching forward by ``reach`` (0..1) of an arm's length.
    The safety monitor's tests walk one into the cell; the camera renders it like any element."""

    waypoints: np.ndarray
    height_m: float = 1.75
    reach: float = 0.5
    floor_z: float = 0.0  # [m] world height of the floor they walk on
    color: tuple[float, float, float] = (0.2, 0.5, 0.3)

    def __post_init__(self) -> None:
        self.waypoints = np.atleast_2d(np.asarray(self.waypoints, dtype=float))
        if self.waypoints.shape[1] != 3 or np.any(np.diff(self.waypoints[:, 0]) <= 0):
            raise ValueError("ScriptedPerson.waypoints: rows of (t, x, y) with increasing t")

    def position(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Where the person stands at ``t`` and the unit direction they face (their walking direction)."""
        w = self.waypoints
        xy = np.array([np.interp(t, w[:, 0], w[:, 1]), np.interp(t, w[:, 0], w[:, 2])])
        if len(w) < 2:
            return xy, np.array([1.0, 0.0])
        k = int(np.clip(np.searchsorted(w[:, 0], t) - 1, 0, len(w) - 2))
        d = w[k + 1, 1:] - w[k, 1:]
        n = np.linalg.norm(d)
        return xy, (d / n if n > 1e-9 else np.array([1.0, 0.0]))

    def capsules(self, t: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """(p0, p1, radius) per body part at time ``t``."""
        xy, f = self.position(t)
        s = self.height_m / 1.75
        side = np.array([-f[1], f[0], 0.0])
        fwd = np.array([f[0], f[1], 0.0])
        p = lambda lateral, forward, z: np.array([xy[0], xy[1], self.floor_z]) + side * lateral + fwd * forward + [0, 0, z * s]  # noqa: E731
        arm = 0.6 * s
        parts = [
            (p(0.1, 0, 0.08), p(0.1, 0, 0.88), 0.075 * s),
            (p(-0.1, 0, 0.08), p(-0.1, 0, 0.88), 0.075 * s),
            (p(0, 0, 0.95), p(0, 0, 1.4), 0.16 * s),
            (p(0, 0, 1.63), p(0, 0, 1.63), 0.11 * s),
        ]
        for lateral in (0.2, -0.2):
            shoulder = p(lateral, 0, 1.42)
            hand = shoulder + arm * (self.reach * fwd + (1 - self.reach) * np.array([0, 0, -1.0]))
            parts.append((shoulder, hand, 0.045 * s))
        return parts

    def mesh(self, t: float) -> SceneMesh:
        return merge([capsule(a, b, r, self.color, label=LABEL_PERSON) for a, b, r in self.capsules(t)], LABEL_PERSON)


def robot_capsules(
    robot, q: np.ndarray, T_world_base: np.ndarray | None = None, radius_m: float = 0.055
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The arm as capsules between consecutive joint origins and on to the flange (world frame)."""
    import pinocchio as pin

    pin.framesForwardKinematics(robot.model, robot.data, np.asarray(q, dtype=float))
    to_base = np.linalg.inv(robot.T_world_base)
    points = [(to_base @ robot.data.oMi[j].homogeneous)[:3, 3] for j in range(1, robot.model.njoints)]
    points.append(
        robot.fk(q)[:3, 3] if np.allclose(robot.T_flange_tcp, np.eye(4)) else (robot.fk(q) @ np.linalg.inv(robot.T_flange_tcp))[:3, 3]
    )
    points.insert(0, (to_base @ robot.T_world_base)[:3, 3])
    T = np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float)
    world = [T[:3, :3] @ pt + T[:3, 3] for pt in points]
    return [(a, b, radius_m) for a, b in zip(world[:-1], world[1:]) if np.linalg.norm(b - a) > 1e-6]


def robot_mesh(robot, q: np.ndarray, T_world_base: np.ndarray | None = None) -> SceneMesh:
    return merge(
        [capsule(a, b, r, (0.75, 0.75, 0.78), label=LABEL_ROBOT) for a, b, r in robot_capsules(robot, q, T_world_base)], LABEL_ROBOT
    )


__all__ = [
    "ARUCO_DICTIONARY",
    "MARKER_IDS",
    "ScriptedPerson",
    "ToolModel",
    "aruco_bits",
    "marker_corners",
    "marker_plate",
    "mould_element",
    "robot_capsules",
    "robot_mesh",
    "table_element",
    "tool_model",
    "LABEL_STATIC",
]
