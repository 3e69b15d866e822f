"""Small triangle meshes for scene elements: boxes, cylinders, spheres, capsules, coloured per face.

The renderer colours a pixel by the triangle it hits, so every element is a ``SceneMesh`` with one
albedo per face (0..1 RGB) and a label saying what it is (mould, tool, person, robot), which the
simulator keeps as per-pixel ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LABEL_STATIC, LABEL_TOOL, LABEL_PERSON, LABEL_ROBOT = 0, 1, 2, 3
LABELS = {"static": LABEL_STATIC, "tool": LABEL_TOOL, "person": LABEL_PERSON, "robot": LABEL_ROBOT}


@dataclass
class SceneMesh:
    """Vertices (V, 3) [m], faces (F, 3), albedo per face (F, 3) in 0..1, one label for all faces."""

    vertices: np.ndarray
    faces: np.ndarray
    colors: np.ndarray
    label: int = LABEL_STATIC

    def transformed(self, T: np.ndarray) -> "SceneMesh":
        T = np.asarray(T, dtype=float)
        return SceneMesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces, self.colors, self.label)


def merge(meshes: list[SceneMesh], label: int | None = None) -> SceneMesh:
    """One mesh from several (faces re-indexed); ``label`` overrides theirs."""
    if not meshes:
        return SceneMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3)), label or 0)
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return SceneMesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets)]),
        np.concatenate([m.colors for m in meshes]),
        meshes[0].label if label is None else label,
    )


def _paint(faces: np.ndarray, color) -> np.ndarray:
    return np.tile(np.asarray(color, dtype=float), (len(faces), 1))


def box(size, color, T: np.ndarray | None = None, label: int = LABEL_STATIC) -> SceneMesh:
    """An axis-aligned box of ``size`` (x, y, z) [m] centred at the origin, then moved by ``T``."""
    hx, hy, hz = np.asarray(size, dtype=float) / 2.0
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    f = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )
    mesh = SceneMesh(v, f, _paint(f, color), label)
    return mesh.transformed(T) if T is not None else mesh


def _frame_along(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """A rotation whose z axis points from p0 to p1."""
    z = p1 - p0
    n = np.linalg.norm(z)
    z = z / n if n > 1e-12 else np.array([0.0, 0.0, 1.0])
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def cylinder(p0, p1, radius: float, color, segments: int = 16, label: int = LABEL_STATIC) -> SceneMesh:
    """A closed cylinder from ``p0`` to ``p1`` [m]."""
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    R = _frame_along(p0, p1)
    a = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a), np.zeros(segments)]) * radius @ R.T
    v = np.concatenate([ring + p0, ring + p1, [p0, p1]])
    i = np.arange(segments)
    j = (i + 1) % segments
    side = np.concatenate([np.column_stack([i, j, j + segments]), np.column_stack([i, j + segments, i + segments])])
    caps = np.concatenate(
        [
            np.column_stack([np.full(segments, 2 * segments), j, i]),
            np.column_stack([np.full(segments, 2 * segments + 1), i + segments, j + segments]),
        ]
    )
    f = np.concatenate([side, caps])
    return SceneMesh(v, f, _paint(f, color), label)


def sphere(center, radius: float, color, segments: int = 12, label: int = LABEL_STATIC) -> SceneMesh:
    """A UV sphere."""
    rings = max(3, segments // 2)
    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.column_stack([(np.sin(t) * np.cos(p)).ravel(), (np.sin(t) * np.sin(p)).ravel(), np.cos(t).ravel()])
    v = np.concatenate([body, [[0, 0, 1], [0, 0, -1]]]) * radius + np.asarray(center, dtype=float)
    faces = []
    for r in range(rings - 2):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            faces += [[a, a + segments, b], [b, a + segments, b + segments]]
    top, bottom, last = len(body), len(body) + 1, (rings - 2) * segments
    for s in range(segments):
        faces.append([top, s, (s + 1) % segments])
        faces.append([bottom, last + (s + 1) % segments, last + s])
    f = np.asarray(faces)
    return SceneMesh(v, f, _paint(f, color), label)


def capsule(p0, p1, radius: float, color, segments: int = 12, label: int = LABEL_STATIC) -> SceneMesh:
    """A capsule (cylinder with hemispherical ends): the usual stand-in for limbs and links."""
    parts = [sphere(p0, radius, color, segments, label), sphere(p1, radius, color, segments, label)]
    if np.linalg.norm(np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)) > 1e-9:
        parts.append(cylinder(p0, p1, radius, color, segments, label))
    return merge(parts, label)
