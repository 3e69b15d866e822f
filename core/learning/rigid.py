"""The rigid-motion baseline: no learning, only what the cell knows.

The mould does not move and its CAD cloud is known, so every observed point that is neither on
the mould nor on the table under it belongs to the tool (or the hand holding it). The tool is
rigid, so its motion between the last frames is one SE(3) transform, found by ICP between its
points in frame t − ``span`` and frame t (the frames are resampled independently, so there are no
point correspondences, only shapes): point-to-plane where the tool's clouds are dense enough to
give normals, point-to-point where they are not, the translation alone where too few points fix
no rotation; a step faster than a hand moves a tool is taken as a mismatch (no motion). That transform, divided into ``span`` equal steps (a constant
twist), is extrapolated: the tool's points of frame t move by one step per future frame, the rest
stay. This is a much stronger bar than constant velocity from nearest neighbours, which
extrapolates resampling noise.

Units: metres. Poses are 4 × 4 homogeneous matrices acting on column vectors.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class RigidConfig:
    """Defaults measured on the held-out dome's recordings at M = 512 (core/learning/README.md):
    30 mm off the mould keeps every mould point out (12 mm let the dome's foot in) and finds
    92 % of the tool's points; a dataset cloud has only 15–40 of them, too few to fix a rotation,
    so small clouds get the translation alone."""

    off_mould_m: float = 0.030  # a point this far from the mould's surface (and above the table) is the tool's
    above_table_m: float = 0.010  # points within this of the mould cloud's lowest z are the table
    cad_neighbours: int = 8  # CAD points per local tangent plane
    span: int = 3  # frames between the two clouds ICP aligns (t − span → t)
    icp_iterations: int = 30
    trim: float = 0.8  # share of the closest correspondences kept per ICP iteration (outliers, occlusion)
    min_points: int = 5  # fewer tool points than this in either frame: no motion estimated (identity)
    rotation_points: int = 60  # fewer: translation only (point-to-point); else point-to-point Kabsch
    plane_points: int = 100  # this many or more in both clouds: point-to-plane (normals need a dense cloud)
    max_step_m: float = 0.02  # 0.6 m/s at 30 fps, 4× the fastest stroke: a faster step is a mismatch → identity


class MouldSurface:
    """The mould's CAD cloud as local tangent planes, for point-to-surface distances [m].

    The CAD cloud is sparse (a few hundred points over the whole mould, centimetres apart), so the
    distance to its nearest point overstates how far a point on the mould is from the surface;
    the distance to the plane fitted through its nearest CAD points does not (within the plane's
    patch), and the in-plane offset is kept apart so points beside the mould's edge still count as
    off it."""

    def __init__(self, cad_xyz: np.ndarray, neighbours: int = 8) -> None:
        cad = np.asarray(cad_xyz, dtype=np.float64)[:, :3]
        self.points = cad
        self.tree = cKDTree(cad)
        k = min(neighbours, len(cad))
        _, idx = self.tree.query(cad, k=k)
        patches = cad[idx] - cad[idx].mean(1, keepdims=True)
        _, _, vt = np.linalg.svd(patches, full_matrices=False)
        self.normals = vt[:, -1]  # smallest principal direction of each patch
        # a point within the patch's own spread (its farthest neighbour) counts as over the patch
        self.spacing = np.linalg.norm(cad[idx[:, -1]] - cad, axis=-1) if k > 1 else np.zeros(len(cad))
        self.z_min = float(cad[:, 2].min())

    def distance(self, xyz: np.ndarray) -> np.ndarray:
        """N → distance [m] of each point to the surface: along the nearest CAD point's normal, or
        to the point itself where it lies beyond half a patch past that point's patch (a mould's
        border sampled between two CAD points still counts as the mould)."""
        xyz = np.asarray(xyz, dtype=np.float64)
        d, i = self.tree.query(xyz)
        rel = xyz - self.points[i]
        normal = np.abs((rel * self.normals[i]).sum(-1))
        return np.where(d <= 1.5 * self.spacing[i], normal, d)


_SURFACES: dict[tuple[bytes, int], MouldSurface] = {}


def surface_of(cad_xyz: np.ndarray, neighbours: int = 8) -> MouldSurface:
    """The ``MouldSurface`` of a CAD cloud, built once per cloud and kept (a few per process: the
    mould of a cell does not change between predictions, and building its planes is the larger
    part of a prediction's cost at M = 2048)."""
    cad = np.ascontiguousarray(np.asarray(cad_xyz, dtype=np.float64)[:, :3])
    key = (hashlib.blake2b(cad.tobytes(), digest_size=16).digest(), neighbours)
    if key not in _SURFACES:
        if len(_SURFACES) >= 16:
            _SURFACES.pop(next(iter(_SURFACES)))
        _SURFACES[key] = MouldSurface(cad, neighbours)
    return _SURFACES[key]


def tool_points(xyz: np.ndarray, surface: MouldSurface, cfg: RigidConfig = RigidConfig()) -> np.ndarray:
    """N bool: the points that are off the mould and above the table (the moving tool)."""
    return (surface.distance(xyz) > cfg.off_mould_m) & (np.asarray(xyz)[:, 2] > surface.z_min + cfg.above_table_m)


def kabsch(a: np.ndarray, b: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
    """4 × 4 rigid transform T minimising Σ w |T·a − b|² over corresponding points a, b (N × 3)."""
    w = np.ones(len(a)) if w is None else np.asarray(w, dtype=np.float64)
    w = w / w.sum()
    ca, cb = w @ a, w @ b
    h = ((a - ca) * w[:, None]).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T))
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r, cb - r @ ca
    return out


def normals_of(points: np.ndarray, neighbours: int = 8) -> np.ndarray:
    """N × 3 unit normals: the smallest principal direction of each point's neighbourhood."""
    k = min(neighbours, len(points))
    _, idx = cKDTree(points).query(points, k=k)
    patches = points[idx] - points[idx].mean(1, keepdims=True)
    return np.linalg.svd(patches, full_matrices=False)[2][:, -1]


def icp(src: np.ndarray, dst: np.ndarray, iterations: int = 30, trim: float = 0.8, metric: str = "plane") -> np.ndarray:
    """4 × 4 T aligning ``src`` onto ``dst`` (N × 3, M × 3, no correspondences): trimmed ICP
    started from the centroids' offset, keeping the ``trim`` closest pairs each iteration.

    ``metric``: "plane" (point-to-plane, Chen & Medioni, linearised in the rotation and
    re-linearised every iteration): the two clouds are independent samples of one surface, and
    point-to-point pulls each point onto the other's nearest sample, biased by about half the
    sample spacing, where point-to-plane only asks it to lie on the surface; it needs normals,
    so a dense ``dst``. "point": point-to-point Kabsch. "translation": the mean offset to the
    nearest points only (a cloud too sparse to fix a rotation)."""
    if metric not in ("plane", "point", "translation"):
        raise ValueError(f"metric must be plane, point or translation, got {metric!r}")
    src, dst = np.asarray(src, np.float64), np.asarray(dst, np.float64)
    tree = cKDTree(dst)
    normals = normals_of(dst) if metric == "plane" else None
    T = np.eye(4)
    T[:3, 3] = dst.mean(0) - src.mean(0)
    keep = max(min(6, len(src)), int(round(trim * len(src))))
    for _ in range(iterations):
        moved = src @ T[:3, :3].T + T[:3, 3]
        d, j = tree.query(moved)
        order = np.argsort(d)[:keep]
        p, q = moved[order], dst[j[order]]
        delta = np.eye(4)
        if metric == "translation":
            delta[:3, 3] = (q - p).mean(0)
        elif metric == "point":
            delta = kabsch(p, q)
        else:
            n = normals[j[order]]
            a = np.concatenate([np.cross(p, n), n], axis=1)  # residual ≈ a · (ω, t) + (p − q)·n
            x, *_ = np.linalg.lstsq(a, -((p - q) * n).sum(-1), rcond=None)
            delta[:3, :3], delta[:3, 3] = Rotation.from_rotvec(x[:3]).as_matrix(), x[3:]
        T = delta @ T
        if np.linalg.norm(delta[:3, :3] - np.eye(3)) < 1e-7 and np.linalg.norm(delta[:3, 3]) < 1e-8:
            break
    return T


def metric_for(n_src: int, n_dst: int, cfg: "RigidConfig") -> str:
    """The ICP metric a pair of tool clouds of these sizes supports (see ``RigidConfig``)."""
    n = min(n_src, n_dst)
    return "plane" if n >= cfg.plane_points else ("point" if n >= cfg.rotation_points else "translation")


def aligned_step(first: np.ndarray, last: np.ndarray, span: int, cfg: "RigidConfig") -> np.ndarray:
    """The per-frame step from ICP of tool cloud ``first`` (frame t − span) onto ``last`` (frame
    t); the identity where the step is implausibly fast (a mismatch, not a motion)."""
    T = icp(first, last, cfg.icp_iterations, cfg.trim, metric_for(len(first), len(last), cfg))
    step = root(T, span)
    return step if np.linalg.norm(step[:3, 3]) <= cfg.max_step_m else np.eye(4)


def root(T: np.ndarray, n: int) -> np.ndarray:
    """The constant-twist step S with Sⁿ = T (rotation divided about its axis, translation solved)."""
    if n == 1:
        return T.copy()
    r1 = Rotation.from_rotvec(Rotation.from_matrix(T[:3, :3]).as_rotvec() / n).as_matrix()
    acc, power = np.zeros((3, 3)), np.eye(3)
    for _ in range(n):
        acc += power
        power = power @ r1
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = r1, np.linalg.solve(acc, T[:3, 3])
    return out


def tool_step(frames_xyz: np.ndarray, surface: MouldSurface, cfg: RigidConfig = RigidConfig()) -> tuple[np.ndarray, np.ndarray]:
    """(per-frame tool motion S (4 × 4), tool mask of the last frame) from frames F × N × 3: ICP of
    the tool's points of frame F−1−span onto frame F−1's, divided into ``span`` equal steps."""
    last = frames_xyz[-1]
    span = min(cfg.span, len(frames_xyz) - 1)
    first = frames_xyz[-1 - span]
    m_last, m_first = tool_points(last, surface, cfg), tool_points(first, surface, cfg)
    if m_last.sum() < cfg.min_points or m_first.sum() < cfg.min_points:
        return np.eye(4), m_last
    return aligned_step(first[m_first], last[m_last], span, cfg), m_last


def extrapolate(last_xyz: np.ndarray, tool: np.ndarray, step: np.ndarray, horizon: int) -> np.ndarray:
    """horizon × N × 3: the tool's points moved by step^h at h = 1 … horizon, the rest still."""
    out = np.repeat(np.asarray(last_xyz, np.float64)[None], horizon, 0)
    T = np.eye(4)
    for h in range(horizon):
        T = step @ T
        out[h, tool] = last_xyz[tool] @ T[:3, :3].T + T[:3, 3]
    return out


def rigid_rollout(frames: np.ndarray, cad: np.ndarray, horizon: int, cfg: RigidConfig = RigidConfig()) -> np.ndarray:
    """B × F × N × ≥3 frames, B × K × ≥3 mould clouds → B × horizon × N × 3 predictions."""
    out = np.empty((len(frames), horizon, frames.shape[2], 3))
    for b in range(len(frames)):
        surface = surface_of(cad[b][:, :3], cfg.cad_neighbours)
        xyz = np.asarray(frames[b][..., :3], np.float64)
        step, tool = tool_step(xyz, surface, cfg)
        out[b] = extrapolate(xyz[-1], tool, step, horizon)
    return out
