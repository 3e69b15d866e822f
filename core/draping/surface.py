"""Closest points and normals on a mould mesh, continued smoothly past its rim.

Kinematic draping places fibre-net nodes one by one on the surface. A ±45° net over a narrow
part needs nodes beyond the part's rim (outside the ply, but on the way to its corners), so a
point whose closest mesh point lies on a rim triangle goes onto the mould's best-fit quadric,
shifted to meet the rim: the surface continued with its overall curvature, as drape tools
extend a part's surface. (A tangent-plane or ruled continuation has zero or negative Gaussian
curvature and folds a fine ±45° net within a few centimetres.) Nodes placed there are flagged
so a caller can tell how much of a result leant on the extension.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry.mesh import Mesh


@dataclass
class Projection:
    points: np.ndarray  # (P, 3) on the surface (or its extension) [m]
    normals: np.ndarray  # (P, 3) unit normals
    extended: np.ndarray  # (P,) bool: projected onto the rim extension


@dataclass
class MeshSurface:
    """A mould mesh with closest-point queries (open3d ray-casting scene)."""

    mesh: Mesh
    _scene: object = field(default=None, repr=False)

    def __post_init__(self) -> None:
        import open3d as o3d

        v = self.mesh.vertices.astype(np.float32)
        f = self.mesh.faces.astype(np.uint32)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(f))
        self._o3d = o3d
        normals, areas = self.mesh.face_normals()
        self.face_normals = normals
        self.rim_face, self.rim_edges = _rim(self.mesh.faces)
        vertex_normals = np.zeros_like(self.mesh.vertices)
        for k in range(3):
            np.add.at(vertex_normals, self.mesh.faces[:, k], normals * areas[:, None])
        self.vertex_normals = vertex_normals / np.maximum(np.linalg.norm(vertex_normals, axis=1, keepdims=True), 1e-300)
        self._quadric = None

    def project(self, points: np.ndarray) -> Projection:
        """Closest points (on the rim extension beyond the rim) and their unit normals."""
        points = np.asarray(points, dtype=float)
        shape = points.shape
        flat = points.reshape(-1, 3)
        query = self._o3d.core.Tensor(flat.astype(np.float32))
        answer = self._scene.compute_closest_points(query)
        closest = answer["points"].numpy().astype(float)
        face = answer["primitive_ids"].numpy().astype(np.int64)
        n = self.face_normals[face]
        # float32 closest points: snap back onto the face plane in float64
        v0 = self.mesh.vertices[self.mesh.faces[face, 0]]
        closest = closest - np.einsum("ij,ij->i", closest - v0, n)[:, None] * n
        offset = flat - closest
        tangential = offset - np.einsum("ij,ij->i", offset, n)[:, None] * n
        beyond = self.rim_face[face] & (np.linalg.norm(tangential, axis=1) > 1e-6)
        if beyond.any():
            closest[beyond], n[beyond] = self._extend(flat[beyond])
        return Projection(closest.reshape(shape), n.reshape(shape), beyond.reshape(shape[:-1]))

    def _extend(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points beyond the rim onto the mould's best-fit quadric (in the frame of its mean
        normal), shifted by the mesh's offset from the quadric at the nearest rim vertex so the
        continuation meets the rim; projected along the mean normal."""
        if self._quadric is None:
            self._fit_quadric()
        frame, coef, tree, offsets = self._quadric
        local = (points - self._origin) @ frame.T
        x, y = local[:, 0], local[:, 1]
        _, nearest = tree.query(local[:, :2])
        z = coef @ np.array([x * x, x * y, y * y, x, y, np.ones_like(x)]) + offsets[nearest]
        gx = 2 * coef[0] * x + coef[1] * y + coef[3]
        gy = coef[1] * x + 2 * coef[2] * y + coef[4]
        n_local = np.c_[-gx, -gy, np.ones_like(x)]
        n_local /= np.linalg.norm(n_local, axis=1, keepdims=True)
        return np.c_[x, y, z] @ frame + self._origin, n_local @ frame

    def _fit_quadric(self) -> None:
        from scipy.spatial import cKDTree

        v = self.mesh.vertices
        normals, areas = self.mesh.face_normals()
        up = (normals * areas[:, None]).sum(axis=0)
        up /= np.linalg.norm(up)
        helper = np.array([1.0, 0, 0]) if abs(up[0]) < 0.9 else np.array([0, 1.0, 0])
        e1 = np.cross(up, helper)
        e1 /= np.linalg.norm(e1)
        frame = np.array([e1, np.cross(up, e1), up])
        self._origin = v.mean(axis=0)
        local = (v - self._origin) @ frame.T
        x, y, z = local.T
        A = np.c_[x * x, x * y, y * y, x, y, np.ones_like(x)]
        coef, *_ = np.linalg.lstsq(A, z, rcond=None)
        rim = np.unique(self.rim_edges)
        offsets = z[rim] - A[rim] @ coef
        self._quadric = (frame, coef, cKDTree(local[rim, :2]), offsets)

    def height_along(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Distance along ``direction`` from each origin to the mesh (inf where the ray misses) [m]."""
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.broadcast_to(np.asarray(direction, dtype=float), origins.shape)
        rays = self._o3d.core.Tensor(np.c_[origins, d].astype(np.float32))
        return self._scene.cast_rays(rays)["t_hit"].numpy().astype(float)


def _rim(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces that touch the rim (by an edge or only a corner: a closest point on the rim may be
    reported on either), and the rim edges (E, 2): edges that no other face shares."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, counts = np.unique(edges, axis=0, return_counts=True)
    rim_edges = unique[counts == 1]
    on_rim = np.zeros(int(faces.max()) + 1, dtype=bool)
    on_rim[rim_edges.ravel()] = True
    return on_rim[faces].any(axis=1), rim_edges
