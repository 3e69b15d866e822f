"""STEP and IGES moulds through OpenCASCADE (the gmsh build): a mesh at a size the project sets,
and what the B-rep says exactly about each face.

A CAD file knows more than any tessellation of it: which faces are planes (exact area, exact
normal, so exact bend angles between them) and which are cylinders, tori or other rounds (exact
radius, from the surface's own principal curvatures, evaluated by the kernel). The mesh handed to
the rest of the pipeline is made here at ``size_m`` so every CAD file is analysed at the same
resolution; :class:`CadFaces` rides along on the :class:`~.mesh.Mesh` so feature extraction can
replace what it measured on triangles with the exact values. Units come from the file (the kernel
converts to metres).
"""

from __future__ import annotations

import math
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MeshError
from .drape_side import DEFAULT_WITHIN_DEG, skin_faces

CAD_SUFFIXES = (".step", ".stp", ".iges", ".igs")
MESH_SIZE_M = 0.006  # the edge length CAD moulds are meshed at (the example moulds' size)
ELEMENTS_PER_CIRCLE = 12  # and at most 30° of turn per triangle on rounds


@dataclass
class CadFaces:
    """Per B-rep face (index = position): kind, exact area [m²], exact unit normal of planes,
    exact radius of single-curved rounds [m] (0 when the face is not one), and each triangle's
    face index."""

    kind: list[str]  # plane | round | other (the kernel's surface type in ``surface_type``)
    surface_type: list[str]
    area_m2: np.ndarray
    normal: np.ndarray  # (n, 3); zeros for non-planes
    radius_m: np.ndarray
    face_of_triangle: np.ndarray

    def transformed(self, R: np.ndarray) -> "CadFaces":
        return CadFaces(self.kind, self.surface_type, self.area_m2, self.normal @ np.asarray(R).T, self.radius_m, self.face_of_triangle)


@contextmanager
def _quiet_stdout():
    """The kernel's STEP translator prints statistics straight to file descriptor 1."""
    fd = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(fd, 1)
        os.close(fd)


def load_cad(
    path: str | Path,
    *,
    size_m: float = MESH_SIZE_M,
    drape_side: np.ndarray | None = None,
    drape_within_deg: float = DEFAULT_WITHIN_DEG,
) -> tuple[np.ndarray, np.ndarray, CadFaces]:
    """Mesh the faces of a STEP / IGES file: vertices (metres), triangles wound like the CAD faces'
    normals, and the exact face data. A solid is cut down to the skin facing ``drape_side`` (a unit
    vector in the file's frame; see :mod:`.drape_side`), wound outward. Raises :class:`MeshError`
    with one line for a file the kernel cannot read, one with no faces, a solid with no drape side
    given (its two skins would both be draped) and a drape side given for a sheet."""
    from .corpus import gmsh_session
    from .topology import orient_faces

    path = Path(path)
    with gmsh_session() as gmsh, _quiet_stdout():
        gmsh.option.setString("Geometry.OCCTargetUnit", "M")
        try:
            gmsh.model.occ.importShapes(str(path))
            gmsh.model.occ.synchronize()
            solids = len(gmsh.model.getEntities(3))
            if len(gmsh.model.getEntities(2)) > 1 and not solids:
                # faces written one by one are sewn to share their seams (sewing one face alone
                # would cut its own seam open)
                gmsh.clear()
                gmsh.option.setNumber("Geometry.OCCSewFaces", 1)
                gmsh.model.occ.importShapes(str(path))
                gmsh.model.occ.synchronize()
        except Exception as exc:  # the kernel says only "could not read"
            raise MeshError(
                f"{path}: the CAD kernel could not read it ({str(exc).strip() or 'no reason given'}); "
                f"re-export it as STEP AP203/AP214/AP242 or IGES"
            ) from None
        faces = [t for _, t in gmsh.model.getEntities(2)]
        if solids and drape_side is None:
            raise MeshError(
                f"{path}: is a solid ({solids} volume(s), {len(faces)} faces): a ply is draped on one skin of it, "
                f"and which one is not in the file; choose the drape side by the direction it faces (recipe: mould: {{mesh: {path.name}, "
                f"drape_side: +z}}, or analyze --drape-side +z), or export only that skin as a surface (sheet) body"
            )
        if drape_side is not None and not solids:
            raise MeshError(
                f"{path}: drape_side chooses a skin of a solid, and this file is a surface (sheet): its faces' normals "
                f"give the drape side; leave drape_side out (flip drapes the other side)"
            )
        if not faces:
            raise MeshError(
                f"{path}: has no faces (only {len(gmsh.model.getEntities(1))} curves and "
                f"{len(gmsh.model.getEntities(0))} points); export the mould's surface, not its sketch"
            )
        o = gmsh.option
        o.setNumber("Mesh.MeshSizeMax", size_m)
        o.setNumber("Mesh.MeshSizeMin", 0.0)
        o.setNumber("Mesh.MeshSizeFromCurvature", ELEMENTS_PER_CIRCLE)
        o.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
        o.setNumber("Mesh.MeshSizeFromPoints", 0)
        o.setNumber("Mesh.Algorithm", 6)
        try:
            gmsh.model.mesh.generate(2)
        except Exception as exc:
            raise MeshError(f"{path}: the CAD faces could not be meshed ({str(exc).strip()}); heal or re-export the surface") from None
        tags, coords, _ = gmsh.model.mesh.getNodes()
        index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
        index[tags.astype(np.int64)] = np.arange(len(tags))
        tris, owner = [], []
        kinds, types, areas, normals, radii = [], [], [], [], []
        face_normal = []
        for k, s in enumerate(faces):
            etypes, _, enodes = gmsh.model.mesh.getElements(2, s)
            f = (
                np.vstack([index[np.asarray(n, dtype=np.int64).reshape(-1, 3)] for t, n in zip(etypes, enodes) if t == 2])
                if any(t == 2 for t in etypes)
                else np.zeros((0, 3), dtype=np.int64)
            )
            tris.append(f)
            owner.append(np.full(len(f), k))
            stype = gmsh.model.getType(2, s)
            types.append(stype)
            areas.append(gmsh.model.occ.getMass(2, s))
            _, _, par = gmsh.model.mesh.getNodes(2, s, includeBoundary=False)
            uv = np.asarray(par, dtype=float)
            if len(uv) == 0:
                lo, hi = gmsh.model.getParametrizationBounds(2, s)
                uv = 0.5 * (np.asarray(lo) + np.asarray(hi))
            uv = uv[: 2 * 50]
            n = np.asarray(gmsh.model.getNormal(s, uv), dtype=float).reshape(-1, 3)
            kmax, kmin, _, _ = gmsh.model.getPrincipalCurvatures(s, uv)
            kmax, kmin = np.abs(np.asarray(kmax)), np.abs(np.asarray(kmin))
            big, small = np.maximum(kmax, kmin), np.minimum(kmax, kmin)
            if stype == "Plane" or float(np.median(big)) < 1e-6:
                kinds.append("plane")
                normals.append(n[0] / np.linalg.norm(n[0]))
                radii.append(0.0)
            elif float(np.median(small)) < 1e-3 * float(np.median(big)) or stype in ("Cylinder", "Torus"):
                kinds.append("round")
                normals.append(np.zeros(3))
                radii.append(float(1.0 / np.median(big)))
            else:
                kinds.append("other")
                normals.append(np.zeros(3))
                radii.append(0.0)
            face_normal.append(n.mean(axis=0))
    from .mesh import Mesh, repair_seams

    cad = CadFaces(kinds, types, np.asarray(areas), np.asarray(normals), np.asarray(radii), np.concatenate(owner))
    extent = float(np.ptp(coords.reshape(-1, 3), axis=0).max())
    mesh = repair_seams(Mesh(coords.reshape(-1, 3), np.vstack(tris), path.name, [], cad), tol_m=max(extent * 1e-6, 1e-7))
    faces_ = orient_faces(mesh.faces, len(mesh.vertices))
    v = mesh.vertices
    if drape_side is not None:
        return _skin(path, v, faces_, mesh.cad, drape_side, drape_within_deg)
    # the side the CAD faces' normals point to, by area: consistent winding first, then that sign
    c = np.cross(v[faces_[:, 1]] - v[faces_[:, 0]], v[faces_[:, 2]] - v[faces_[:, 0]])
    fn = np.asarray(face_normal)[mesh.cad.face_of_triangle]
    if float(np.einsum("ij,ij->", c, fn)) < 0:
        faces_ = faces_[:, [0, 2, 1]]
    return mesh.vertices, faces_, mesh.cad


def _skin(
    path: Path, v: np.ndarray, faces: np.ndarray, cad: CadFaces, direction: np.ndarray, within_deg: float
) -> tuple[np.ndarray, np.ndarray, CadFaces]:
    """The solid's triangles wound outward, cut down to the skin facing ``direction``."""
    from dataclasses import replace

    rel = v - v.mean(axis=0)
    volume = float(np.einsum("ij,ij->i", rel[faces[:, 0]], np.cross(rel[faces[:, 1]], rel[faces[:, 2]])).sum())
    if volume < 0:
        faces = faces[:, [0, 2, 1]]
    chosen = skin_faces(v, faces, cad.face_of_triangle, direction, within_deg)
    keep = np.isin(cad.face_of_triangle, chosen)
    if not keep.any():
        raise MeshError(
            f"{path}: no face of the solid faces within {within_deg:g} deg of drape side "
            f"[{direction[0]:.3g}, {direction[1]:.3g}, {direction[2]:.3g}]; name the direction the drape side faces, "
            f"or widen drape_within_deg"
        )
    faces = faces[keep]
    used, local = np.unique(faces, return_inverse=True)
    return v[used], local.reshape(-1, 3), replace(cad, face_of_triangle=cad.face_of_triangle[keep])


def describe(cad: CadFaces) -> str:
    """One line for the notes: what the B-rep holds (its faces the mesh has)."""
    meshed = np.unique(cad.face_of_triangle)
    counts: dict[str, int] = {}
    for k in meshed:
        counts[cad.surface_type[k]] = counts.get(cad.surface_type[k], 0) + 1
    rounds = cad.radius_m[meshed][cad.radius_m[meshed] > 0]
    radii = ", ".join(f"R{r * 1000:.1f}" for r in sorted(set(np.round(rounds, 5)))) if len(rounds) else "none"
    skin = f" of {len(cad.kind)}" if len(meshed) < len(cad.kind) else ""
    return (
        f"B-rep: {len(meshed)}{skin} faces ({', '.join(f'{n} {t}' for t, n in sorted(counts.items()))}); "
        f"round radii {radii} mm; meshed at {MESH_SIZE_M * 1000:.0f} mm, at most {360 / ELEMENTS_PER_CIRCLE:.0f} deg a triangle on rounds"
    )


def bend_between(n_a: np.ndarray, n_b: np.ndarray) -> float:
    """Angle between two plane normals [rad]."""
    return float(math.acos(float(np.clip(np.dot(n_a, n_b), -1.0, 1.0))))
