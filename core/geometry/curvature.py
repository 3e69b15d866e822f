"""Bends across mesh edges and local surface fits: the measurements feature extraction reads.

Face normals are denoised by a bilateral filter over edge neighbours before any angle is read:
plain averaging would round a sharp crease into a fake fillet, while the bilateral weight
(which ignores neighbours whose normal differs a lot) keeps creases and removes scan noise.
Curvature across an edge is its dihedral angle over the distance between the two face centroids,
so fillets read as 1 / radius at any resolution. Areas are characterised by quadric fits over a
metric neighbourhood, which average thousands of points and so hold up under noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .neighbours import ball_pairs
from .mesh import Mesh
from .topology import Topology


@dataclass
class EdgeBends:
    """Per interior edge: the two faces, signed dihedral [rad] (positive = convex, the surface
    turns away from its normals), centroid distance across the edge [m], edge length [m]."""

    index: np.ndarray  # indices into Topology.edges
    faces: np.ndarray  # (n, 2)
    angle: np.ndarray
    across: np.ndarray
    length: np.ndarray

    @property
    def curvature(self) -> np.ndarray:
        """Signed curvature across each edge [1/m]."""
        return self.angle / np.maximum(self.across, 1e-12)


def bilateral_normals(topo: Topology, normals: np.ndarray, areas: np.ndarray, iterations: int, sigma_rad: float) -> np.ndarray:
    """Face normals after ``iterations`` passes of area- and similarity-weighted averaging with
    edge neighbours; neighbours across a bend much larger than ``sigma_rad`` barely count."""
    inner = topo.interior
    a = np.r_[topo.edge_faces[inner, 0], topo.edge_faces[inner, 1]]
    b = np.r_[topo.edge_faces[inner, 1], topo.edge_faces[inner, 0]]
    nf = len(normals)
    # one sparse matrix whose values are refreshed each pass: a product is cheaper than bincounts
    order = np.lexsort((b, a))
    a, b = a[order], b[order]
    W = sp.csr_matrix((np.ones(len(a), dtype=np.float32), (a, b)), shape=(nf, nf))
    W.sort_indices()
    # single precision is ample for a smoothing weight and halves the memory traffic
    n = normals.astype(np.float32)
    areas = areas.astype(np.float32)
    area_b = areas[b]
    inv_s2 = np.float32(1.0 / sigma_rad**2)
    for _ in range(iterations):
        cos = np.einsum("ij,ij->i", n[a], n[b])
        # 1 - cos ≈ θ²/2, so this is a Gaussian in the angle between the two normals
        W.data = area_b * np.exp((cos - np.float32(1.0)) * inv_s2)
        acc = n * areas[:, None] + W @ n
        n = acc / np.maximum(np.linalg.norm(acc, axis=1), np.float32(1e-30))[:, None]
    return n.astype(np.float64)


def edge_bends(
    mesh: Mesh, topo: Topology, normals: np.ndarray, raw_normals: np.ndarray | None = None
) -> tuple[EdgeBends, np.ndarray | None]:
    """Signed dihedral angles and centroid distances of every interior edge (and, given
    ``raw_normals``, the signed curvature the same edges show with those normals)."""
    idx = topo.interior
    fa, fb = topo.edge_faces[idx, 0], topo.edge_faces[idx, 1]
    v = mesh.vertices
    e = v[topo.edges[idx, 1]] - v[topo.edges[idx, 0]]
    length = np.linalg.norm(e, axis=1)
    t = e / np.maximum(length, 1e-300)[:, None]
    c = v[mesh.faces].mean(axis=1)
    dc = c[fb] - c[fa]
    across_vec = dc - np.einsum("ij,ij->i", dc, t)[:, None] * t
    across = np.linalg.norm(across_vec, axis=1)

    def signed(nrm: np.ndarray) -> np.ndarray:
        na, nb = nrm[fa], nrm[fb]
        angle = np.arctan2(np.linalg.norm(np.cross(na, nb), axis=1), np.einsum("ij,ij->i", na, nb))
        return np.where(np.einsum("ij,ij->i", nb - na, dc) >= 0, angle, -angle)

    bends = EdgeBends(idx, np.c_[fa, fb], signed(normals), across, length)
    raw = None if raw_normals is None else signed(raw_normals) / np.maximum(across, 1e-12)
    return bends, raw


def vertex_normals(mesh: Mesh, face_normals: np.ndarray, face_areas: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals from (filtered) face normals."""
    nv = len(mesh.vertices)
    acc = np.zeros((nv, 3))
    for k in range(3):
        w = face_normals[:, k] * face_areas
        for j in range(3):
            acc[:, k] += np.bincount(mesh.faces[:, j], weights=w, minlength=nv)
    return acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]


@dataclass
class QuadricFits:
    """Principal curvatures at sample points [1/m], signed like the dihedrals (convex positive)."""

    points: np.ndarray  # (S, 3)
    k1: np.ndarray  # larger signed principal curvature
    k2: np.ndarray
    ok: np.ndarray  # the fit had enough well-spread neighbours
    k_error: np.ndarray  # standard error of the curvatures from the fit residuals [1/m]

    @property
    def gaussian(self) -> np.ndarray:
        return self.k1 * self.k2

    @property
    def max_abs(self) -> np.ndarray:
        return np.maximum(np.abs(self.k1), np.abs(self.k2))

    @property
    def min_abs(self) -> np.ndarray:
        return np.minimum(np.abs(self.k1), np.abs(self.k2))


def quadric_fits(
    centres: np.ndarray,
    centre_normals: np.ndarray,
    points: np.ndarray,
    radius: float,
    min_neighbours: int = 12,
) -> QuadricFits:
    """Fit z = a x² + b xy + c y² + d x + e y + f around each centre (z along its normal) to the
    ``points`` within ``radius``, and read the principal curvatures of the fitted surface."""
    tree = cKDTree(points)
    owner, flat = ball_pairs(tree, centres, radius, workers=-1)
    counts = np.bincount(owner, minlength=len(centres))
    n = centre_normals / np.linalg.norm(centre_normals, axis=1)[:, None]
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    e2 = np.cross(n, e1)
    rel = (points[flat] - centres[owner]) / radius  # scaled for conditioning
    x = np.einsum("ij,ij->i", rel, e1[owner])
    y = np.einsum("ij,ij->i", rel, e2[owner])
    z = np.einsum("ij,ij->i", rel, n[owner])
    design = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=1)  # (P, 6)
    s = len(centres)
    ata = np.zeros((s, 6, 6))
    atz = np.zeros((s, 6))
    zz = np.bincount(owner, weights=z * z, minlength=s)
    for i in range(6):
        atz[:, i] = np.bincount(owner, weights=design[:, i] * z, minlength=s)
        for j in range(i, 6):
            ata[:, i, j] = ata[:, j, i] = np.bincount(owner, weights=design[:, i] * design[:, j], minlength=s)
    # a light ridge on the quadratic terms: a strip too narrow to show curvature reads as flat
    ridge = 1e-3 * np.maximum(counts, 1)
    for i in range(3):
        ata[:, i, i] += ridge
    # and a far lighter one on the rest: neighbours all on one line (a CAD strip's edge) leave the
    # system singular, and a fit across them carries no curvature anyway
    for i in range(3, 6):
        ata[:, i, i] += 1e-9 * np.maximum(counts, 1)
    ok = counts >= min_neighbours
    ata[~ok] = np.eye(6)
    coef = np.linalg.solve(ata, atz[..., None])[..., 0]
    a, b, c, d, e = (coef[:, i] for i in range(5))
    rss = np.maximum(zz - 2 * np.einsum("si,si->s", coef, atz) + np.einsum("si,sij,sj->s", coef, ata, coef), 0.0)
    var = rss / np.maximum(counts - 6, 1)
    inv_diag = np.diagonal(np.linalg.inv(ata), axis1=1, axis2=2)
    k_error = 2.0 * np.sqrt(var * np.maximum(inv_diag[:, 0], inv_diag[:, 2])) / radius
    # the fit was in units of radius: second derivatives scale by 1 / radius
    hxx, hxy, hyy = 2 * a / radius, b / radius, 2 * c / radius
    w2 = 1.0 + d * d + e * e
    det_i = w2
    k_gauss = (hxx * hyy - hxy * hxy) / (w2 * det_i)
    mean = ((1 + e * e) * hxx - 2 * d * e * hxy + (1 + d * d) * hyy) / (2 * w2**1.5)
    disc = np.sqrt(np.maximum(mean * mean - k_gauss, 0.0))
    # z along the normal: a convex surface curves to negative z, so flip to make convex positive
    k1, k2 = -(mean - disc), -(mean + disc)
    return QuadricFits(centres, np.where(ok, k1, 0.0), np.where(ok, k2, 0.0), ok, np.where(ok, k_error, np.inf))


def ball_normals(centroids: np.ndarray, normals: np.ndarray, areas: np.ndarray, radius: float) -> np.ndarray:
    """Face normals averaged, area-weighted, over the faces whose centroids lie within ``radius``
    [m] of each face's centroid.

    The area-weighted sum of a patch's normals is its projected area vector, which depends on the
    patch's border alone (Stokes): noise on the vertices inside it cancels, a sliver folded over by
    noise counts negatively as it should, and what is left tilts by about the vertex noise over the
    patch's radius. On a circular fillet a ball centred on the face averages symmetrically about its
    own normal, so a fillet's turn is kept; a crease is rounded over ``radius`` on either side.
    """
    acc, _, _ = ball_sums(cKDTree(centroids), centroids, normals, areas, radius, with_self=True)
    return acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]


def ball_sums(
    tree: cKDTree, centres: np.ndarray, normals: np.ndarray, areas: np.ndarray, radius: float, with_self: bool = False, chunk: int = 20000
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per centre: the area-weighted sum of the normals of the points of ``tree`` within ``radius``,
    their area and their count (without the point at the centre itself unless ``with_self``).
    Done in chunks of centres, so that a fine mesh's millions of pairs are never held at once."""
    acc = np.zeros((len(centres), 3))
    area = np.zeros(len(centres))
    count = np.zeros(len(centres), dtype=np.int64)
    for lo in range(0, len(centres), chunk):
        part = centres[lo : lo + chunk]
        owner, flat = ball_pairs(tree, part, radius, workers=-1)
        d = np.linalg.norm(tree.data[flat] - part[owner], axis=1)
        keep = d > 0 if not with_self else np.ones(len(flat), dtype=bool)
        owner, flat = owner[keep], flat[keep]
        w = areas[flat]
        for k in range(3):
            acc[lo : lo + len(part), k] = np.bincount(owner, weights=w * normals[flat, k], minlength=len(part))
        area[lo : lo + len(part)] = np.bincount(owner, weights=w, minlength=len(part))
        count[lo : lo + len(part)] = np.bincount(owner, minlength=len(part))
    return acc, area, count


def vertex_noise(
    mesh: Mesh,
    normals: np.ndarray,
    areas: np.ndarray,
    near_m: float = 0.006,
    flat_m: float = 0.015,
    min_faces: int = 30,
    exact_m: float = 1e-6,
    exact_share: float = 0.1,
    max_faces: int = 5000,
    seed: int = 0,
) -> float:
    """A measure of the scatter of the vertices off the surface [m], read on the flat parts of the
    mould: proportional to the noise, about 0.6 σ for Gaussian noise of σ per coordinate (the
    median below, of a tilt that is itself a median-like spread); the normals' averaging ball is
    sized from this figure, as measured, not from σ.

    A triangle of height l whose vertices are displaced by σ off the surface tilts by about 2 σ / l
    against the mean normal of the faces around it. Read where the surface within ``flat_m`` is
    flat to a few degrees (a fillet's or a CAD strip's facets turn by their tessellation, not by
    noise), against the faces within ``near_m`` (a ball that small is symmetric about the face, so
    a gentle curve cancels out of it), the median of tilt × l / 2 is the figure. An exact
    tessellation (a mesher's, a CAD export's: its vertices lie on the surface) reads zero, and a
    mesh where a tenth of the area or more lies on faces exactly coplanar
    with a neighbour (one lifts out of the other's plane by no more than ``exact_m``) is taken as
    exact outright: no noise leaves two faces coplanar.
    """
    topo = mesh.topology()
    inner = topo.interior
    fa, fb = topo.edge_faces[inner, 0], topo.edge_faces[inner, 1]
    tri = mesh.vertices[mesh.faces]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    height = 2.0 * areas / np.maximum(longest, 1e-300)
    # the lift of a face out of its neighbour's plane: its turn times the lesser height
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", normals[fa], normals[fb]), -1.0, 1.0))
    coplanar = angle * np.minimum(height[fa], height[fb]) <= exact_m
    exact = np.zeros(len(normals), dtype=bool)
    exact[fa[coplanar]] = exact[fb[coplanar]] = True
    if areas[exact].sum() >= exact_share * areas.sum():
        # planes tessellated exactly flat: the vertices lie on the surface, whatever tilts the
        # facets of its curved faces show
        return 0.0
    c = mesh.vertices[mesh.faces].mean(axis=1)
    # read at a few thousand faces at most: a median needs no more
    idx = np.arange(len(c))
    if len(idx) > max_faces:
        idx = np.sort(np.random.default_rng(seed).choice(idx, max_faces, replace=False))
    near_sum, _, near_count = ball_sums(cKDTree(c), c[idx], normals, areas, near_m)
    # flatness from the normals averaged over the near ball (the noise itself must not make a
    # plane look bent): how well those of the faces read within flat_m agree
    smooth = near_sum + normals[idx] * areas[idx, None]
    smooth /= np.maximum(np.linalg.norm(smooth, axis=1), 1e-300)[:, None]
    big_sum, big_area, _ = ball_sums(cKDTree(c[idx]), c[idx], smooth, areas[idx], flat_m, with_self=True)
    flatness = np.linalg.norm(big_sum, axis=1) / np.maximum(big_area, 1e-300)
    # a face needs a few others close by to be compared with, and the mesh a few dozen such faces
    # for a median to mean anything (a CAD export's planes are a handful of fans: nothing to read)
    ok = (areas[idx] > 0) & (near_count >= 2) & (flatness >= math.cos(math.radians(5.0)))
    if ok.sum() < min_faces:
        # too little flat surface to read (a small part decimated to a few planes and its fillets):
        # every face with neighbours close by, the near ball being symmetric on a fillet too
        ok = (areas[idx] > 0) & (near_count >= 2)
        if ok.sum() < min_faces:
            return 0.0
    mean = near_sum[ok] / np.maximum(np.linalg.norm(near_sum[ok], axis=1), 1e-300)[:, None]
    tilt = np.arccos(np.clip(np.einsum("ij,ij->i", normals[idx[ok]], mean), -1.0, 1.0))
    # the face's least height: a sliver tilts by the wobble of its vertices over that height
    return float(np.median(0.5 * tilt * height[idx[ok]]))
