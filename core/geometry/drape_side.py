"""Choosing the drape side of a solid: the faces of the one skin a ply goes on.

A solid's B-rep holds both skins of a part (and its thickness faces), and which one is draped is
not in the file. A person names it by a direction, ``+z`` or ``[0, 0.3, 1]`` (in the file's frame),
and an angle: the CAD faces whose outward normals, averaged over the face, point within that angle
of the direction are the skin, together with every face joined to them across a smooth seam (a
fillet running into a vertical wall belongs to the skin the fillet is on; a thickness face meets
the skin at a sharp edge and does not).
"""

from __future__ import annotations

import math
import re

import numpy as np

from .topology import topology

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}
DEFAULT_WITHIN_DEG = 60.0
SMOOTH_SEAM_DEG = 20.0  # faces meeting at a smaller bend across their seam are one skin


def parse_direction(value: object) -> np.ndarray:
    """A unit vector from ``+z`` / ``-x`` / ``y`` or three numbers; ValueError with the accepted
    forms otherwise (the caller names the place)."""
    if isinstance(value, str):
        m = re.fullmatch(r"\s*([+-]?)\s*([xyzXYZ])\s*", value)
        if not m:
            raise ValueError(f"drape side {value!r} is not a direction; use +x, -x, +y, -y, +z, -z or [x, y, z]")
        v = np.asarray(AXES[m.group(2).lower()]) * (-1.0 if m.group(1) == "-" else 1.0)
        return v
    try:
        v = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"drape side {value!r} is not a direction; use +x, -x, +y, -y, +z, -z or [x, y, z]") from None
    if v.shape != (3,) or not np.isfinite(v).all() or np.linalg.norm(v) < 1e-12:
        raise ValueError(f"drape side {value!r} is not a direction; give three finite numbers, not all zero")
    return v / np.linalg.norm(v)


def check_within(within_deg: float) -> float:
    """The angle [deg] if it can select faces (0 < angle < 180), else ValueError."""
    if not (isinstance(within_deg, (int, float)) and math.isfinite(within_deg) and 0.0 < within_deg < 180.0):
        raise ValueError(f"drape_within_deg {within_deg!r} must be an angle above 0 and below 180 degrees")
    return float(within_deg)


def skin_faces(
    vertices: np.ndarray, faces: np.ndarray, face_of_triangle: np.ndarray, direction: np.ndarray, within_deg: float
) -> np.ndarray:
    """Indices of the CAD faces that make the skin facing ``direction``.

    ``faces`` must wind outward (normals out of the solid). Seeds are the faces whose area-weighted
    mean normal is within ``within_deg`` of ``direction``; the skin grows from them across seams
    where the triangles on the two sides bend by less than :data:`SMOOTH_SEAM_DEG`.
    """
    v = vertices
    cross = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    area = 0.5 * np.linalg.norm(cross, axis=1)
    unit = cross / np.maximum(2.0 * area, 1e-300)[:, None]
    n_cad = int(face_of_triangle.max()) + 1
    mean = np.stack([np.bincount(face_of_triangle, weights=cross[:, k], minlength=n_cad) for k in range(3)], axis=1)
    norm = np.linalg.norm(mean, axis=1)
    # a face whose normals cancel (a full cylinder) faces no way: it joins only by its seams
    cos = np.where(norm > 1e-12 * max(float(norm.max()), 1e-300), (mean @ direction) / np.maximum(norm, 1e-300), -1.0)
    selected = cos >= math.cos(math.radians(within_deg))
    topo = topology(faces, len(v))
    two = topo.interior
    fa, fb = topo.edge_faces[two, 0], topo.edge_faces[two, 1]
    ca, cb = face_of_triangle[fa], face_of_triangle[fb]
    seam = ca != cb
    bend = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", unit[fa[seam]], unit[fb[seam]]), -1.0, 1.0)))
    smooth = bend < SMOOTH_SEAM_DEG
    pa, pb = ca[seam][smooth], cb[seam][smooth]
    while True:
        grow = np.zeros(n_cad, dtype=bool)
        grow[pb[selected[pa]]] = True
        grow[pa[selected[pb]]] = True
        grow &= ~selected
        if not grow.any():
            break
        selected |= grow
    return np.flatnonzero(selected)
