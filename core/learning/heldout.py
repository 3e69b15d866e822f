"""Is the held-out mould new? How much of one mould's surface another has, however it is placed.

A mould held out of training says something about generalisation only if no training mould has
its shape: a rotated, moved or mirrored copy would be a training mould in disguise. This measures
the share of mould A's surface that lies within ``tol_m`` of mould B's surface under the rigid
placement that makes it largest: A's area-weighted surface samples are put onto B by their
principal axes (every proper and mirrored correspondence of the axes, so a symmetric or
mirrored copy is found too), each start refined by point-to-surface ICP, the best kept. A copy
scores 1; shapes that merely both have some flat plate score what that plate covers.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import Mesh

SHARED_TOL_M = 0.003  # within this of the other surface counts as shared (scan noise, tessellation)
MAX_SHARED = 0.5  # a held-out mould may share at most this much of its surface with a training one


@dataclass(frozen=True)
class Shared:
    share: float  # of A's surface within tol of B's at the best placement, 0..1
    rms_m: float  # RMS distance of A's samples to B at that placement
    T_b_a: np.ndarray  # the placement (4 × 4, may be a reflection)


def surface_samples(mesh: Mesh, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` points spread over the mesh by area (n × 3)."""
    _, area = mesh.face_normals()
    faces = rng.choice(len(mesh.faces), size=n, p=area / area.sum())
    r1, r2 = np.sqrt(rng.random(n)), rng.random(n)
    tri = mesh.vertices[mesh.faces[faces]]
    return (1 - r1)[:, None] * tri[:, 0] + (r1 * (1 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]


def _axes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = points.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((points - c).T))
    return c, vectors


def _kabsch(a: np.ndarray, b: np.ndarray, reflect: bool) -> tuple[np.ndarray, np.ndarray]:
    """R, t minimising |R a + t − b| with det R = −1 if ``reflect`` else +1."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.eye(3)
    d[2, 2] = np.sign(np.linalg.det(vt.T @ u.T)) * (-1.0 if reflect else 1.0)
    R = vt.T @ d @ u.T
    return R, cb - R @ ca


def shared_surface(
    a: Mesh, b: Mesh, tol_m: float = SHARED_TOL_M, n: int = 1500, coarse: int = 250, keep: int = 4, iterations: int = 40, seed: int = 0
) -> Shared:
    """The most of ``a``'s surface that lies on ``b``'s under one rigid placement (see the module).

    Every start is run with ``coarse`` of A's samples, the ``keep`` best are refined with ``n``, and
    the share is taken against B's exact surface."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(b.vertices.astype(np.float32)), o3d.core.Tensor(b.faces.astype(np.uint32)))
    rng = np.random.default_rng(seed)
    pa, pb = surface_samples(a, n, rng), surface_samples(b, n, rng)
    dense = surface_samples(b, 20 * n, rng)  # ICP's correspondences: a k-d tree on dense samples; the share on the surface itself
    tree = cKDTree(dense)

    def icp(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        reflect, last = bool(np.linalg.det(R) < 0), np.inf
        for _ in range(iterations):  # until the RMS distance to the samples stops falling (0.01 mm)
            d, idx = tree.query(points @ R.T + t, eps=0.5)  # approximate neighbours while converging
            rms = float(np.sqrt(np.mean(d * d)))
            if last - rms < 1e-5:
                break
            last = rms
            R, t = _kabsch(points, dense[idx], reflect)
        d, _ = tree.query(points @ R.T + t)
        return R, t, float(np.mean(d < tol_m))

    (ca, va), (cb, vb) = _axes(pa), _axes(pb)
    starts = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[list(perm), range(3)] = signs
            R = vb @ P @ va.T
            starts.append(icp(pa[:coarse], R, cb - R @ ca))
    starts.sort(key=lambda s: -s[2])
    best = Shared(-1.0, np.inf, np.eye(4))
    for R0, t0, _ in starts[:keep]:
        R, t, _ = icp(pa, R0, t0)
        moved = pa @ R.T + t
        on = scene.compute_closest_points(o3d.core.Tensor(moved.astype(np.float32)))["points"].numpy().astype(float)
        d = np.linalg.norm(moved - on, axis=1)
        share = float(np.mean(d < tol_m))
        if share > best.share:
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            best = Shared(share, float(np.sqrt(np.mean(d * d))), T)
    return best
