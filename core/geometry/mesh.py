"""Mould meshes: loading STL / OBJ / PLY in any pose and refusing ones that cannot be used.

A mould is draped on the side its face normals point to, so a mesh must be consistently
oriented; an open sheet's winding is taken as given (there is no inside to check it against),
a closed solid that is inside out is turned. Errors are :class:`MeshError` with one line that
names the file and the fix, because the CLI prints exactly that line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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
CAD_SUFFIXES = (".step", ".stp", ".iges", ".igs")  # read through the CAD kernel (core/geometry/cad.py)


@dataclass
class Mesh:
    """A triangle mesh in metres: vertices (V, 3) float, faces (F, 3) int, normals by winding."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    notes: list[str] = field(default_factory=list)
    cad: Any = None  # CadFaces when the mesh was made from a B-rep: exact data per CAD face
    _topology: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)

    def topology(self) -> Topology:
        """The edge topology of the faces, computed once: loading checks it and feature extraction
        reads it, and on a CAD export of a few hundred thousand triangles each computation is a
        noticeable part of `analyze`. Faces are changed by assigning a new array, never in place,
        and a new array is a new topology."""
        if self._topology is None or self._topology[0] is not self.faces:
            self._topology = (self.faces, topology(self.faces, len(self.vertices)))
        return self._topology[1]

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
        cad = None if self.cad is None else self.cad.transformed(T[:3, :3])
        return Mesh(self.vertices @ T[:3, :3].T + T[:3, 3], self.faces.copy(), self.name, list(self.notes), cad)


def load_mesh(
    path: str | Path,
    *,
    units: str = "m",
    pose: np.ndarray | None = None,
    flip: bool = False,
    drape_side: Any = None,
    drape_within_deg: float | None = None,
) -> Mesh:
    """Read a mould mesh (or a STEP / IGES file, meshed by the CAD kernel), scale it to metres,
    check it, and place it at ``pose`` (4 × 4).

    ``units`` is what a mesh file's numbers mean (``m``, ``cm``, ``mm``, ``in``); a CAD file says its
    own units. The ply goes on the side the normals point to; ``flip`` drapes the other side. A
    solid CAD file is draped on the skin facing ``drape_side`` (``+z``, ``-x``, ... or three numbers,
    in the file's frame), its faces within ``drape_within_deg`` of it and those joined to them
    smoothly (see :mod:`.drape_side`).
    """
    path = Path(path)
    if units not in UNITS_M:
        raise MeshError(f"{path}: unknown units {units!r}; use one of {', '.join(UNITS_M)}")
    if not path.is_file():
        raise MeshError(f"{path}: no such file; check the path")
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES + CAD_SUFFIXES:
        raise MeshError(f"{path}: unsupported mould format {path.suffix!r}; export it as STEP, IGES, STL, OBJ or PLY")
    if drape_side is not None and suffix not in CAD_SUFFIXES:
        raise MeshError(
            f"{path}: drape_side chooses a skin of a solid STEP or IGES file; a mesh's normals give its drape side (flip drapes the other)"
        )
    if suffix in CAD_SUFFIXES:
        from .cad import describe, load_cad
        from .drape_side import DEFAULT_WITHIN_DEG, check_within, parse_direction

        side = None
        within = DEFAULT_WITHIN_DEG if drape_within_deg is None else drape_within_deg
        if drape_side is not None:
            try:
                side, within = parse_direction(drape_side), check_within(within)
            except ValueError as exc:
                raise MeshError(f"{path}: {exc}") from None
        vertices, faces, cad = load_cad(path, drape_side=side, drape_within_deg=within)
        mesh = Mesh(vertices, faces, name=path.name, notes=[describe(cad)], cad=cad)
        units = "m"
    else:
        vertices, faces = _read(path)
        mesh = Mesh(vertices * UNITS_M[units], faces, name=path.name)
    if flip:
        mesh.faces = mesh.faces[:, [0, 2, 1]].copy()
        mesh.notes.append("draped on the side opposite the file's normals (flip)")
    mesh = check_mesh(mesh, source=str(path), units=units)
    if pose is not None:
        mesh = mesh.transformed(pose)
    return mesh


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    if path.suffix.lower() == ".stl":
        binary = _read_binary_stl(path)
        if binary is not None:
            return binary
    import open3d as o3d  # heavy; only loading needs it

    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        raw = o3d.io.read_triangle_mesh(str(path), enable_post_processing=False, print_progress=False)
        # STL stores each triangle's corners separately; identical corners are one vertex
        raw.remove_duplicated_vertices()
    return np.asarray(raw.vertices, dtype=float), np.asarray(raw.triangles, dtype=np.int64)


_HASH = (np.uint64(0x9E3779B97F4A7C15), np.uint64(0xC2B2AE3D27D4EB4F), np.uint64(0x165667B19E3779F9))  # odd multipliers
_STL_RECORD = np.dtype([("normal", "<f4", 3), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _read_binary_stl(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """A binary STL's triangles with identical corners joined into one vertex, read straight into
    arrays (a CAD export of a few hundred thousand triangles in a tenth of a second); None when the
    file is not binary STL (an ASCII one: its size does not match the triangle count)."""
    size = path.stat().st_size
    if size < 84:
        return None
    with path.open("rb") as fh:
        data = fh.read()
    n = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if size != 84 + _STL_RECORD.itemsize * n:
        return None
    corners = np.frombuffer(data, dtype=_STL_RECORD, count=n, offset=84)["corners"].reshape(-1, 3)
    # identical corners have identical bits: sort them by a hash of their bits (one 64-bit key,
    # a fraction of the time a sort on three keys takes) and number the runs; should two different
    # corners ever share a hash, the rows themselves are sorted instead
    bits = np.ascontiguousarray(corners).view(np.uint32)
    wide = bits.astype(np.uint64)
    with np.errstate(over="ignore"):
        key = (wide[:, 0] * _HASH[0]) ^ (wide[:, 1] * _HASH[1]) ^ (wide[:, 2] * _HASH[2])
    order = np.argsort(key, kind="stable")
    sk, sb = key[order], bits[order]
    new = np.r_[True, sk[1:] != sk[:-1]]
    if (sb != sb[np.flatnonzero(new)[np.cumsum(new) - 1]]).any():
        order = np.lexsort((bits[:, 2], bits[:, 1], bits[:, 0]))
        sb = bits[order]
        new = np.r_[True, (sb[1:] != sb[:-1]).any(axis=1)]
    # vertices numbered in the order the file first names them (the sort is stable: a run starts
    # at its first corner in the file), as a mesh library's reader numbers them
    first = order[new]
    rank = np.empty(len(first), dtype=np.int64)
    rank[np.argsort(first)] = np.arange(len(first))
    index = np.empty(len(order), dtype=np.int64)
    index[order] = rank[np.cumsum(new) - 1]
    return corners[np.sort(first)].astype(np.float64), index.reshape(-1, 3)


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
        raise MeshError(f"{source}: mesh spans {extent:.1f} m, which looks like millimetres declared as {units!r}; declare units='mm'")
    if units == "mm" and extent < MIN_MOULD_EXTENT_M:
        raise MeshError(f"{source}: mesh spans {extent * 1000:.3f} mm, which looks like metres declared as 'mm'; declare units='m'")
    # faces with repeated corners or no area carry no normal; they are dropped, not refused
    repeated = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    _, areas = Mesh(v, f).face_normals()
    bad = repeated | (areas <= (extent * 1e-9) ** 2)
    notes = list(mesh.notes)
    cad = mesh.cad
    if bad.any():
        notes.append(f"dropped {int(bad.sum())} degenerate faces")
        f = f[~bad]
        if cad is not None:
            cad = CadLike.keep(cad, ~bad)
        if len(f) == 0:
            raise MeshError(f"{source}: every triangle is degenerate; re-export the mesh")
    used = np.unique(f)
    if len(used) < len(v):
        remap = np.full(len(v), -1, dtype=np.int64)
        remap[used] = np.arange(len(used))
        v, f = v[used], remap[f]
    mesh = Mesh(v, f, mesh.name, notes, cad)
    mesh = repair_seams(mesh, tol_m=max(extent * 1e-6, 1e-7))
    topo = mesh.topology()
    _check_topology(topo, source)
    if topo.is_closed and _signed_volume(mesh) < 0:
        mesh.faces = mesh.faces[:, [0, 2, 1]].copy()
        mesh.notes.append("closed mesh was inside out; faces turned so normals point outward")
    return mesh


class CadLike:
    """Keeping a B-rep's per-triangle face index in step when triangles are dropped or split."""

    @staticmethod
    def keep(cad: Any, mask: np.ndarray) -> Any:
        from dataclasses import replace

        return replace(cad, face_of_triangle=cad.face_of_triangle[mask])

    @staticmethod
    def take(cad: Any, index: np.ndarray) -> Any:
        from dataclasses import replace

        return replace(cad, face_of_triangle=cad.face_of_triangle[index])


def repair_seams(mesh: Mesh, tol_m: float) -> Mesh:
    """Join what CAD exports leave apart along face seams: vertices within ``tol_m`` of each other
    become one, and a border vertex lying on another triangle's border edge (a T-junction) splits
    that triangle, so that neighbouring faces share edges and bends across seams can be read."""
    from scipy.spatial import cKDTree

    from .neighbours import ball_pairs

    v, f = mesh.vertices, mesh.faces
    notes = list(mesh.notes)
    # weld: each vertex to the lowest index within tol
    pairs = cKDTree(v).query_pairs(tol_m, output_type="ndarray")
    if len(pairs):
        import scipy.sparse as sp
        from scipy.sparse.csgraph import connected_components

        g = sp.csr_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(v), len(v)))
        _, lab = connected_components(g, directed=False)
        _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
        f = inv[f]
        v = v[first]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[keep]
        cad = None if mesh.cad is None else CadLike.keep(mesh.cad, keep)
        notes.append(f"joined {len(mesh.vertices) - len(v)} duplicated vertices along seams")
        mesh = Mesh(v, f, mesh.name, notes, cad)
    total = 0
    for _ in range(8):  # a triangle with several T-vertices on one edge is split once per pass
        topo = mesh.topology()
        border = np.flatnonzero(topo.edge_faces[:, 1] < 0)
        if not len(border):
            break
        bv = np.unique(topo.edges[border])
        a = mesh.vertices[topo.edges[border, 0]]
        b = mesh.vertices[topo.edges[border, 1]]
        mid, half = 0.5 * (a + b), 0.5 * np.linalg.norm(b - a, axis=1)
        tree = cKDTree(mesh.vertices[bv])
        # every (border edge, border vertex near it) pair at once: the vertex splits the edge when it
        # lies on it, strictly between its ends; the one nearest the middle is taken
        k, near = ball_pairs(tree, mid, half + tol_m, return_sorted=False)
        c = bv[near]
        ends = topo.edges[border[k]]
        d = b[k] - a[k]
        t = np.einsum("ij,ij->i", mesh.vertices[c] - a[k], d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300)
        off = np.linalg.norm(mesh.vertices[c] - (a[k] + t[:, None] * d), axis=1)
        ok = (c != ends[:, 0]) & (c != ends[:, 1]) & (t > 1e-6) & (t < 1 - 1e-6) & (off <= tol_m)
        if not ok.any():
            break
        k, c, t = k[ok], c[ok], t[ok]
        pick = np.lexsort((np.abs(t - 0.5), k))
        pick = pick[np.r_[True, k[pick][1:] != k[pick][:-1]]]
        split_edge, split_vertex = border[k[pick]].tolist(), c[pick].tolist()
        f = mesh.faces
        drop = np.zeros(len(f), dtype=bool)
        new, src = [], []
        for e, p in zip(split_edge, split_vertex):
            face = int(topo.edge_faces[e, 0])
            if drop[face]:
                continue
            i, j = topo.edges[e]
            tri = f[face].tolist()
            pi, pj = tri.index(i), tri.index(j)
            if (pj - pi) % 3 != 1:
                i, j = j, i
            c = [x for x in tri if x != i and x != j][0]
            new += [[i, p, c], [p, j, c]]
            src += [face, face]
            drop[face] = True
        total += int(drop.sum())
        index = np.r_[np.flatnonzero(~drop), np.asarray(src, dtype=np.int64)]
        cad = None if mesh.cad is None else CadLike.take(mesh.cad, index)
        mesh = Mesh(mesh.vertices, np.vstack([f[~drop], np.asarray(new, dtype=np.int64)]), mesh.name, mesh.notes, cad)
    if total:
        mesh.notes.append(f"split {total} triangles at T-junctions along seams")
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
