"""Mould meshes: loading STL / OBJ / PLY in any pose and refusing ones that cannot be used.

A mould is draped on the side its face normals point to, so a mesh must be consistently
oriented; an open sheet's winding is taken as given (there is no inside to check it against),
a closed solid that is inside out is turned. Errors are :class:`MeshError` with one line that
names the file and the fix, because the CLI prints exactly that line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .topology import Topology, topology

# Unit names a person may declare, and their size in metres.
UNITS_M = {"m": 1.0, "cm": 1e-2, "mm": 1e-3, "in": 0.0254}
# A mould larger than this (in metres) is not a mould: its file was most likely written in mm.
MAX_MOULD_EXTENT_M = 20.0
# A mould smaller than this (in metres) after declaring mm was most likely written in metres.
MIN_MOULD_EXTENT_M = 0.01
SUFFIXES = (".stl", ".obj", ".ply")


@dataclass
class Mesh:
    """A triangle mesh in metres: vertices (V, 3) float, faces (F, 3) int, normals by winding."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    notes: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    @property
    def n_faces(self) -> int:
        return int(len(self.faces))

    def face_normals(self) -> tuple[np.ndarray, np.ndarray]:
        """Unit face normals (F, 3) and face areas (F,) [m²]."""
        v = self.vertices
        cross = np.cross(v[self.faces[:, 1]] - v[self.faces[:, 0]], v[self.faces[:, 2]] - v[self.faces[:, 0]])
        norm = np.linalg.norm(cross, axis=1)
        return cross / np.maximum(norm, 1e-300)[:, None], 0.5 * norm

    def area(self) -> float:
        """Total surface area [m²]."""
        return float(self.face_normals()[1].sum())

    def transformed(self, T: np.ndarray) -> "Mesh":
        """The mesh moved by a 4 × 4 rigid transform (a mould's pose in the cell)."""
        T = np.asarray(T, dtype=float)
        return Mesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces.copy(), self.name, list(self.notes))


def load_mesh(path: str | Path, *, units: str = "m", pose: np.ndarray | None = None) -> Mesh:
    """Read a mould mesh, scale it to metres, check it, and place it at ``pose`` (4 × 4).

    ``units`` is what the file's numbers mean (``m``, ``cm``, ``mm``, ``in``).
    """
    path = Path(path)
    if units not in UNITS_M:
        raise MeshError(f"{path}: unknown units {units!r}; use one of {', '.join(UNITS_M)}")
    if not path.is_file():
        raise MeshError(f"{path}: no such file; check the path")
    if path.suffix.lower() not in SUFFIXES:
        raise MeshError(f"{path}: unsupported mesh format {path.suffix!r}; export it as STL, OBJ or PLY")
    vertices, faces = _read(path)
    mesh = Mesh(vertices * UNITS_M[units], faces, name=path.name)
    mesh = check_mesh(mesh, source=str(path), units=units)
    if pose is not None:
        mesh = mesh.transformed(pose)
    return mesh


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import open3d as o3d  # heavy; only loading needs it

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        raw = o3d.io.read_triangle_mesh(str(path), enable_post_processing=False, print_progress=False)
        # STL stores each triangle's corners separately; identical corners are one vertex
        raw.remove_duplicated_vertices()
    return np.asarray(raw.vertices, dtype=float), np.asarray(raw.triangles, dtype=np.int64)


def check_mesh(mesh: Mesh, *, source: str, units: str = "m") -> Mesh:
    """Validate a mesh already in metres; returns it cleaned (degenerate faces dropped, an
    inside-out closed solid turned), or raises :class:`MeshError` naming ``source`` and the fix."""
    v, f = mesh.vertices, mesh.faces
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"{source}: mesh is empty (no triangles); check the file is a triangle mesh export")
    if not np.isfinite(v).all():
        raise MeshError(f"{source}: mesh has non-finite vertex coordinates; re-export it")
    extent = float(np.ptp(v, axis=0).max())
    if extent > MAX_MOULD_EXTENT_M:
        raise MeshError(
            f"{source}: mesh spans {extent:.1f} m, which looks like millimetres declared as {units!r}; "
            f"declare units='mm'"
        )
    if units == "mm" and extent < MIN_MOULD_EXTENT_M:
        raise MeshError(
            f"{source}: mesh spans {extent * 1000:.3f} mm, which looks like metres declared as 'mm'; declare units='m'"
        )
    # faces with repeated corners or no area carry no normal; they are dropped, not refused
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    _, areas = Mesh(v, f).face_normals()
    bad = repeated | (areas <= (extent * 1e-9) ** 2)
    notes = list(mesh.notes)
    if bad.any():
        notes.append(f"dropped {int(bad.sum())} degenerate faces")
        f = f[~bad]
        if len(f) == 0:
            raise MeshError(f"{source}: every triangle is degenerate; re-export the mesh")
    used = np.unique(f)
    if len(used) < len(v):
        remap = np.full(len(v), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        v, f = v[used], remap[f]
    mesh = Mesh(v, f, mesh.name, notes)
    topo = topology(mesh.faces, len(mesh.vertices))
    _check_topology(topo, source)
    if topo.is_closed and _signed_volume(mesh) < 0:
        mesh.faces = mesh.faces[:, [0, 2, 1]].copy()
        mesh.notes.append("closed mesh was inside out; faces turned so normals point outward")
    return mesh


def _check_topology(topo: Topology, source: str) -> None:
    if topo.n_nonmanifold_edges:
        i = topo.nonmanifold_example
        raise MeshError(
            f"{source}: mesh is non-manifold ({topo.n_nonmanifold_edges} edges shared by more than two triangles, "
            f"e.g. between vertices {i[0]} and {i[1]}); repair it (e.g. remove duplicate or internal faces) and re-export"
        )
    if topo.n_inconsistent_edges:
        i = topo.inconsistent_example
        raise MeshError(
            f"{source}: mesh is inconsistently oriented ({topo.n_inconsistent_edges} edges where neighbouring "
            f"triangles wind the same way, e.g. between vertices {i[0]} and {i[1]}); unify the face orientation and re-export"
        )


def _signed_volume(mesh: Mesh) -> float:
    v = mesh.vertices - mesh.vertices.mean(axis=0)
    a, b, c = v[mesh.faces[:, 0]], v[mesh.faces[:, 1]], v[mesh.faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def save_mesh(mesh: Mesh, path: str | Path) -> None:
    """Write a mesh (binary PLY or STL by suffix), in metres."""
    import open3d as o3d

    path = Path(path)
    raw = o3d.geometry.TriangleMesh()
    raw.vertices = o3d.utility.Vector3dVector(mesh.vertices)
    raw.triangles = o3d.utility.Vector3iVector(mesh.faces.astype(np.int32))
    if path.suffix.lower() == ".stl":
        raw.compute_triangle_normals()
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        ok = o3d.io.write_triangle_mesh(str(path), raw, write_ascii=False, compressed=False, print_progress=False)
    if not ok:
        raise MeshError(f"{path}: could not write the mesh; check the folder exists and is writable")
