"""Loading moulds: formats, units, pose, and the errors a person can act on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from drapecell.core.errors import MeshError
from drapecell.core.geometry.examples import omega_stringer
from drapecell.core.geometry.mesh import Mesh, check_mesh, load_mesh, save_mesh
from drapecell.core.geometry.topology import topology


@pytest.fixture(scope="module")
def stringer() -> Mesh:
    return omega_stringer(0.02).mesh


def _write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> None:
    lines = [f"v {x} {y} {z}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj"])
def test_every_format_loads_the_same_surface(tmp_path, stringer, suffix):
    path = tmp_path / f"m{suffix}"
    if suffix == ".obj":
        _write_obj(path, stringer.vertices, stringer.faces)
    else:
        save_mesh(stringer, path)
    mesh = load_mesh(path)
    assert mesh.n_faces == stringer.n_faces
    assert len(mesh.vertices) == len(stringer.vertices)  # STL corners merged back into vertices
    assert mesh.area() == pytest.approx(stringer.area(), rel=1e-6)


def test_millimetres_declared_as_metres_is_refused_with_the_fix(tmp_path, stringer):
    path = tmp_path / "mm.ply"
    save_mesh(Mesh(stringer.vertices * 1000, stringer.faces), path)
    with pytest.raises(MeshError, match=r"mm\.ply.*looks like millimetres.*units='mm'"):
        load_mesh(path)
    mesh = load_mesh(path, units="mm")
    assert mesh.area() == pytest.approx(stringer.area(), rel=1e-6)


def test_metres_declared_as_millimetres_is_refused(tmp_path, stringer):
    path = tmp_path / "m.ply"
    save_mesh(stringer, path)
    with pytest.raises(MeshError, match="looks like metres"):
        load_mesh(path, units="mm")


def test_pose_moves_the_mould(tmp_path, stringer):
    path = tmp_path / "m.ply"
    save_mesh(stringer, path)
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    mesh = load_mesh(path, pose=T)
    assert np.allclose(mesh.vertices, stringer.vertices + [1.0, 2.0, 3.0])


def test_empty_mesh_is_refused(tmp_path):
    path = tmp_path / "empty.obj"
    path.write_text("v 0 0 0\nv 1 0 0\n")
    with pytest.raises(MeshError, match=r"empty\.obj: mesh is empty"):
        load_mesh(path)


def test_missing_and_unknown_files(tmp_path):
    with pytest.raises(MeshError, match="no such file"):
        load_mesh(tmp_path / "nope.stl")
    (tmp_path / "m.dxf").write_text("x")
    with pytest.raises(MeshError, match="export it as STEP, IGES, STL, OBJ or PLY"):
        load_mesh(tmp_path / "m.dxf")
    with pytest.raises(MeshError, match="unknown units"):
        load_mesh(tmp_path / "m.dxf", units="furlong")
    (tmp_path / "m.step").write_text("x")
    with pytest.raises(MeshError, match="CAD kernel could not read it"):
        load_mesh(tmp_path / "m.step")


def test_non_manifold_mesh_is_refused(stringer):
    # a fin: a third triangle on an edge that already has two
    topo = topology(stringer.faces, len(stringer.vertices))
    a, b = topo.edges[topo.interior[len(topo.interior) // 2]]
    v = np.vstack([stringer.vertices, stringer.vertices[a] + [0, 0, 0.05]])
    f = np.vstack([stringer.faces, [a, b, len(v) - 1]])
    with pytest.raises(MeshError, match="fin.ply: mesh is non-manifold.*repair"):
        check_mesh(Mesh(v, f), source="fin.ply")


def test_inconsistent_orientation_is_refused(stringer):
    f = stringer.faces.copy()
    f[::7] = f[::7, ::-1]
    with pytest.raises(MeshError, match="inconsistently oriented.*unify"):
        check_mesh(Mesh(stringer.vertices, f), source="x.stl")


def test_closed_mesh_inside_out_is_turned():
    # a tetrahedron wound inwards
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float) * 0.1
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    mesh = check_mesh(Mesh(v, f), source="tet")
    assert any("inside out" in n for n in mesh.notes)
    centre = v.mean(axis=0)
    normals, _ = mesh.face_normals()
    centroids = v[mesh.faces].mean(axis=1)
    assert (np.einsum("ij,ij->i", normals, centroids - centre) > 0).all()


def test_degenerate_faces_are_dropped(stringer):
    f = np.vstack([stringer.faces, [[0, 0, 1]]])
    mesh = check_mesh(Mesh(stringer.vertices, f), source="x")
    assert mesh.n_faces == stringer.n_faces
