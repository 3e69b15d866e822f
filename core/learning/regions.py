"""Regions of a mould: the pieces a tool is chosen for, each with its local point cloud.

A feature (an edge or an area from ``geometry.features``) is too coarse to learn tool choice
from: the held-out dome has three of them. A laminator also does not pick one tool per feature:
they work the middle of a large area with the stamp and its margins with a blade. So a region is a
disc of ``REGION_RADIUS_M`` on the mould around a centre on one feature — centres every
``spacing_m`` along an edge's centre line, or spread by farthest-point sampling over an area's
faces — and its cloud is the mould's own surface (the CAD points, unoccluded) inside that disc,
with normals. Nothing here knows which tool goes where: that is ``tool_expert`` (the truth) and
``tool_choice`` (the learned scores).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..geometry.features import AreaFeature, EdgeFeature, Features
from ..geometry.mesh import Mesh
from ..perception.cloud import farthest_point_sample

REGION_RADIUS_M = 0.05  # a tool's reach plus its run-out: what a laminator looks at to choose
REGION_POINTS = 128  # points per region cloud (K)
SURFACE_DENSITY_PER_M2 = 40_000.0  # mould samples: about one per 5 mm × 5 mm
NORMAL_RADIUS_M = 0.015  # normals averaged over this, so an edge's normal is its faces' bisector


@dataclass
class Region:
    """One region: where it is, which feature it belongs to, its local geometry and its cloud."""

    id: str  # "<feature id>/<index>"
    mould: str
    feature_id: str
    feature_kind: str  # outside | inside | flat | single_curved | double_curved
    centre: np.ndarray  # (3,) on the surface [m, mould frame]
    normal: np.ndarray  # (3,) unit, towards the ply
    tangent: np.ndarray  # (3,) unit: along an edge, or an area's first principal axis
    slope_rad: float  # angle of the normal to the vertical (+z)
    border_m: float  # distance to the nearest surface not on this feature, or the mould's rim [m]
    fillet_radius_m: float  # an edge's fillet radius (0 when sharp; NaN for areas)
    points: np.ndarray = field(repr=False)  # K × 6: xyz [m, mould frame] + unit normal
    mesh: Mesh | None = field(default=None, repr=False)  # the mould it lies on (for rendering a start scene)

    @property
    def is_edge(self) -> bool:
        return self.feature_kind in ("inside", "outside")


class MouldSurface:
    """Dense area-weighted samples of a mould with face normals, and a k-d tree over them."""

    def __init__(self, mesh: Mesh, seed: int = 0, density_per_m2: float = SURFACE_DENSITY_PER_M2) -> None:
        from scipy.spatial import cKDTree

        rng = np.random.default_rng(seed)
        normals, area = mesh.face_normals()
        n = max(2000, int(area.sum() * density_per_m2))
        face = rng.choice(len(mesh.faces), size=n, p=area / area.sum())
        r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
        tri = mesh.vertices[mesh.faces[face]]
        self.xyz = (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
        self.normals = normals[face]
        self.face = face
        self.tree = cKDTree(self.xyz)
        self.mesh = mesh

    def normal_at(self, p: np.ndarray, radius_m: float = NORMAL_RADIUS_M) -> np.ndarray:
        idx = self.tree.query_ball_point(p, radius_m) or [int(self.tree.query(p)[1])]
        nrm = self.normals[idx].sum(axis=0)
        return nrm / max(float(np.linalg.norm(nrm)), 1e-12)

    def snap(self, p: np.ndarray) -> np.ndarray:
        """The nearest surface sample to ``p`` (a centre line can lie off the surface of a fillet)."""
        return self.xyz[int(self.tree.query(p)[1])]

    def cloud(self, centre: np.ndarray, rng: np.random.Generator, k: int = REGION_POINTS, radius_m: float = REGION_RADIUS_M) -> np.ndarray:
        """K × 6 samples within ``radius_m`` of ``centre`` (drawn with replacement when fewer)."""
        idx = np.asarray(self.tree.query_ball_point(centre, radius_m), dtype=np.int64)
        if len(idx) == 0:
            idx = np.asarray([int(self.tree.query(centre)[1])])
        pick = rng.choice(idx, size=k, replace=len(idx) < k)
        return np.concatenate([self.xyz[pick], self.normals[pick]], axis=1)


def _rim_points(mesh: Mesh) -> np.ndarray:
    """Midpoints of the mesh's boundary edges (edges used by one face): the mould's rim."""
    e = np.sort(mesh.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, count = np.unique(e, axis=0, return_counts=True)
    rim = uniq[count == 1]
    return mesh.vertices[rim].mean(axis=1) if len(rim) else np.empty((0, 3))


def _resample(line: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return line[:1]
    grid = np.arange(spacing / 2, s[-1], spacing) if s[-1] > spacing else np.array([s[-1] / 2])
    return np.column_stack([np.interp(grid, s, line[:, k]) for k in range(3)])


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-12 else fallback


def regions_of(
    mesh: Mesh, features: Features, mould: str, spacing_m: float = 0.05, seed: int = 0, surface: MouldSurface | None = None
) -> list[Region]:
    """Regions on every feature of ``mesh``: edge centres ``spacing_m`` apart along each centre line,
    area centres spread by FPS over the area's faces, about one per ``spacing_m``². Deterministic
    for a given ``seed`` (it fixes the surface samples and each region's points)."""
    from scipy.spatial import cKDTree

    surface = surface or MouldSurface(mesh, seed)
    rng = np.random.default_rng(seed)
    face_centroid = mesh.vertices[mesh.faces].mean(axis=1)
    rim = _rim_points(mesh)
    up = np.array([0.0, 0.0, 1.0])
    out: list[Region] = []
    for fi, feat in enumerate(features.all()):
        if isinstance(feat, EdgeFeature):
            centres, tangents = [], []
            for line in feat.polylines:
                pts = _resample(np.asarray(line, dtype=float), spacing_m)
                grad = np.gradient(np.asarray(line, dtype=float), axis=0) if len(line) > 1 else np.zeros((1, 3))
                for p in pts:
                    j = int(np.argmin(np.linalg.norm(np.asarray(line) - p, axis=1)))
                    centres.append(surface.snap(p))
                    tangents.append(_unit(grad[j], np.array([1.0, 0.0, 0.0])))
            fillet = float(feat.radius_m)
            border = np.full(len(centres), np.nan)
        else:
            assert isinstance(feat, AreaFeature)
            faces = np.asarray(feat.faces, dtype=np.int64)
            count = max(1, math.ceil(feat.area_m2 / spacing_m**2))
            pick = farthest_point_sample(face_centroid[faces], min(count, len(faces)))
            centres = [surface.snap(c) for c in face_centroid[faces[np.unique(pick)]]]
            tangents = [np.asarray(feat.axes[0], dtype=float)] * len(centres)
            fillet = math.nan
            others = face_centroid[features.face_label != fi]  # face_label indexes features.all()
            near = np.concatenate([others, rim]) if len(others) or len(rim) else np.empty((0, 3))
            tree = cKDTree(near) if len(near) else None
            border = np.array([float(tree.query(c)[0]) if tree is not None else math.inf for c in centres])
        for i, c in enumerate(centres):
            nrm = surface.normal_at(c)
            t = tangents[i] - np.dot(tangents[i], nrm) * nrm
            t = _unit(t, _unit(np.cross(nrm, up), np.array([1.0, 0.0, 0.0])))
            slope = float(np.arccos(np.clip(np.dot(nrm, up), -1.0, 1.0)))
            out.append(
                Region(
                    f"{feat.id}/{i}",
                    mould,
                    feat.id,
                    feat.kind,
                    np.asarray(c, dtype=float),
                    nrm,
                    t,
                    slope,
                    float(border[i]),
                    fillet,
                    surface.cloud(c, rng).astype(np.float32),
                    mesh,
                )
            )
    return out


def mould_regions(name: str, spacing_m: float = 0.05, seed: int = 0) -> tuple[Mesh, Features, list[Region]]:
    """An example mould (``examples/moulds/<name>.ply``) with its extracted features and regions."""
    from ..geometry.features import extract_features
    from .demos import load_mould

    mesh = load_mould(name)
    features = extract_features(mesh)
    return mesh, features, regions_of(mesh, features, name, spacing_m, seed)
