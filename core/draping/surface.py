"""Closest points and normals on a mould mesh, continued past its rim along its tangent planes.

Kinematic draping places fibre-net nodes one by one on the surface. A ±45° net over a narrow
part needs nodes beyond the part's rim (outside the ply, but on the way to its corners), so a
point whose closest mesh point lies on a rim triangle is projected onto that triangle's plane:
the surface continued with its edge tangent (a C1 extension, as drape tools do). Such nodes are
counted so a caller can tell how much of a result leant on the extension.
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
        """Points beyond the rim onto the ruled continuation of the surface: through the nearest
        rim point, in the tangent plane of the rim's (interpolated) vertex normal there, so the
        extension is continuous all along the rim and around its corners."""
        v = self.mesh.vertices
        a, b = v[self.rim_edges[:, 0]], v[self.rim_edges[:, 1]]
        ab = b - a
        t = np.clip(np.einsum("pej,ej->pe", points[:, None, :] - a[None], ab) / np.einsum("ej,ej->e", ab, ab), 0.0, 1.0)
        foot = a[None] + t[..., None] * ab[None]
        k = np.argmin(np.einsum("pej,pej->pe", points[:, None] - foot, points[:, None] - foot), axis=1)
        rows = np.arange(len(points))
        q, tk = foot[rows, k], t[rows, k][:, None]
        n = (1 - tk) * self.vertex_normals[self.rim_edges[k, 0]] + tk * self.vertex_normals[self.rim_edges[k, 1]]
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        offset = points - q
        return points - np.einsum("ij,ij->i", offset, n)[:, None] * n, n

    def height_along(self, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Distance along ``direction`` from each origin to the mesh (inf where the ray misses) [m]."""
        origins = np.asarray(origins, dtype=float).reshape(-1, 3)
        d = np.broadcast_to(np.asarray(direction, dtype=float), origins.shape)
        rays = self._o3d.core.Tensor(np.c_[origins, d].astype(np.float32))
        return self._scene.cast_rays(rays)["t_hit"].numpy().astype(float)


def _rim(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Faces with at least one edge that no other face shares, and those rim edges (E, 2)."""
    edges = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    unique, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
    boundary = counts[inverse.ravel()] == 1
    return boundary.reshape(3, -1).any(axis=0), unique[counts == 1]
