"""The mould corpus, CAD import and tessellation independence, on a few corpus moulds (the
benchmark, bench/bench_feature_corpus.py, runs all of them)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.sparse.csgraph import connected_components

from drapecell.core.errors import MeshError
from drapecell.core.geometry import corpus as C
from drapecell.core.geometry.accuracy import score
from drapecell.core.geometry.curvature import quadric_fits
from drapecell.core.geometry.features import extract_features
from drapecell.core.geometry.mesh import Mesh, load_mesh, save_mesh
from drapecell.core.geometry.topology import face_adjacency, orient_faces, topology


# the tests that mesh corpus moulds with gmsh take minutes on a 2-core machine: `pytest -m slow`
heavy = pytest.mark.slow


@pytest.fixture(scope="module")
def moulds():
    return {m.name: m for m in C.corpus(0)}


def test_corpus_is_seeded_and_covers_the_families(moulds):
    assert len(moulds) >= 50
    assert {m.family for m in moulds.values()} >= {"hat", "omega", "z", "c", "l", "step", "tray", "boss", "shell"}
    again = C.corpus(0)
    assert [m.params for m in again] == [m.params for m in moulds.values()]
    assert [m.params for m in C.corpus(1)] != [m.params for m in again]
    radii = [e["radius_m"] for m in moulds.values() for e in m.edges]
    assert min(radii) <= 0.002 + 1e-9 and max(radii) >= 0.03 - 1e-9
    assert any(e["closed"] for m in moulds.values() for e in m.edges)
    assert any(not e["closed"] for m in moulds.values() for e in m.edges)


def _through_file(mesh: Mesh, tmp_path, name: str) -> Mesh:
    """As a user has it: an STL in millimetres, loaded with units='mm'."""
    path = tmp_path / f"{name}.stl"
    save_mesh(Mesh(mesh.vertices * 1000.0, mesh.faces), path)
    return load_mesh(path, units="mm")


# decimated + noisy meshes do not meet these bounds yet (see bench/bench_feature_corpus.py)
@heavy
@pytest.mark.parametrize("style", ["uniform", "cad"])
def test_same_features_whatever_the_tessellation(moulds, style, tmp_path):
    m = moulds["z_1"]
    truth = m.truth()
    mesh = _through_file(C.tessellate(m, style), tmp_path, style)
    feats = extract_features(mesh)
    sc = score(feats, truth, mesh.vertices, mesh.faces)
    assert sc.found_fraction >= 0.98
    assert sc.false_length_m <= 0.02 * sc.true_edge_length_m
    for e, t in zip(
        sorted(feats.edges, key=lambda e: e.polylines[0][:, 2].mean()),
        sorted(truth["edges"], key=lambda e: np.mean(np.asarray(e["polyline"])[:, 2])),
    ):
        assert e.kind == t["kind"]
        assert abs(math.degrees(e.bend_angle_rad) - t["bend_angle_deg"]) <= 3.0
        assert e.radius_m == pytest.approx(t["radius_m"], rel=0.2)


@heavy
def test_a_decimated_plane_s_slivers_are_not_read_as_bends(moulds, tmp_path, monkeypatch):
    # decimation leaves slivers a fraction of a millimetre across on the planes: their normals turn
    # with any wobble of the vertices, and read per edge the wall between the two fillets of this
    # Z fell apart into bands that joined both fillets (no edge was found at all)
    monkeypatch.setattr(C, "NOISE_SIGMA_M", 0.0)
    m = moulds["z_0"]
    truth = m.truth()
    mesh = _through_file(C.tessellate(m, "decimated"), tmp_path, "decimated")
    feats = extract_features(mesh)
    sc = score(feats, truth, mesh.vertices, mesh.faces)
    assert sc.found_fraction >= 0.98 and sc.false_length_m <= 0.02 * sc.true_edge_length_m
    got = sorted((e.kind, e.radius_m) for e in feats.edges)
    want = sorted((e["kind"], e["radius_m"]) for e in truth["edges"])
    assert [k for k, _ in got] == [k for k, _ in want]
    assert all(abs(r - t) <= 0.05 * t for (_, r), (_, t) in zip(got, want))
    assert [a.kind for a in feats.areas] == ["flat"] * len(truth["areas"])


@heavy
def test_cad_style_seams_are_joined(moulds, tmp_path):
    """Duplicated seam vertices and T-junctions leave a CAD export in pieces until repaired."""
    raw = C.tessellate(moulds["hat_1"], "cad")
    pieces, _ = connected_components(face_adjacency(topology(raw.faces, len(raw.vertices)), raw.n_faces), directed=False)
    assert pieces > 1
    mesh = _through_file(raw, tmp_path, "hat")
    topo = topology(mesh.faces, len(mesh.vertices))
    joined, _ = connected_components(face_adjacency(topo, mesh.n_faces), directed=False)
    assert joined == 1
    assert any("T-junction" in n for n in mesh.notes)


@heavy
def test_step_gives_exact_radius_bend_and_area(moulds, tmp_path):
    m = moulds["omega_2"]
    path = tmp_path / "omega.step"
    C.write_step(m, path)
    assert "MILLI" in path.read_text()  # written in millimetres, read as metres
    mesh = load_mesh(path)
    assert mesh.cad is not None
    feats = extract_features(mesh)
    truth = m.truth()
    sc = score(feats, truth, mesh.vertices, mesh.faces)
    assert sc.found_fraction >= 0.98 and sc.false_length_m <= 0.02 * sc.true_edge_length_m
    for t in truth["edges"]:
        z = np.asarray(t["polyline"])[:, [0, 2]].mean(axis=0)
        e = min(feats.edges, key=lambda e: np.linalg.norm(e.polylines[0][:, [0, 2]].mean(axis=0) - z))
        assert e.kind == t["kind"]
        assert e.radius_m == pytest.approx(t["radius_m"], rel=0.01)
        assert math.degrees(e.bend_angle_rad) == pytest.approx(t["bend_angle_deg"], abs=0.01)
    assert max(abs(a["relative_error"]) for a in sc.areas) < 0.05


def test_flip_drapes_the_other_side(moulds, tmp_path):
    path = tmp_path / "l.step"
    C.write_step(moulds["l_0"], path)
    kinds = {e.kind for e in extract_features(load_mesh(path)).edges}
    flipped = {e.kind for e in extract_features(load_mesh(path, flip=True)).edges}
    assert kinds == {"inside"} and flipped == {"outside"}


def _write_with_gmsh(path, build):
    with C.gmsh_session() as gmsh:
        build(gmsh.model.occ)
        gmsh.model.occ.synchronize()
        gmsh.write(str(path))


def test_unusable_cad_files_get_one_line(tmp_path):
    solid = tmp_path / "block.step"
    _write_with_gmsh(solid, lambda occ: occ.addBox(0, 0, 0, 100, 50, 10))
    with pytest.raises(MeshError, match=r"is a solid .*drape side") as info:
        load_mesh(solid)
    assert "\n" not in str(info.value)
    wire = tmp_path / "sketch.step"
    _write_with_gmsh(wire, lambda occ: occ.addLine(occ.addPoint(0, 0, 0), occ.addPoint(100, 0, 0)))
    with pytest.raises(MeshError, match="has no faces"):
        load_mesh(wire)


def test_quadric_fit_on_collinear_neighbours_does_not_crash():
    """A CAD strip's vertices lie on lines: the fit there is singular and must read as no curvature."""
    x = np.linspace(-0.01, 0.01, 40)
    pts = np.c_[x, np.zeros_like(x), np.zeros_like(x)]
    fits = quadric_fits(pts[:3], np.tile([0.0, 0, 1], (3, 1)), pts, 0.02)
    assert np.isfinite(fits.k1).all() and np.isfinite(fits.k2).all()


def test_orient_faces_makes_winding_consistent():
    faces = np.array([[0, 1, 2], [2, 1, 3], [2, 3, 4]])
    faces_bad = faces.copy()
    faces_bad[1] = faces_bad[1, [0, 2, 1]]
    assert topology(faces_bad, 5).n_inconsistent_edges > 0
    fixed = orient_faces(faces_bad, 5)
    assert topology(fixed, 5).n_inconsistent_edges == 0
    assert (fixed[0] == faces[0]).all()


def test_a_step_written_after_a_step_was_read_keeps_its_millimetres(moulds, tmp_path):
    """OpenCASCADE keeps its length unit process-wide: after an import (into metres) a written STEP
    came out 1000 times too large, and meshing it at 6 mm never ended."""
    first, second = tmp_path / "l.step", tmp_path / "omega.step"
    C.write_step(moulds["l_0"], first)
    load_mesh(first)
    C.write_step(moulds["omega_2"], second)
    extent = np.ptp(load_mesh(second).vertices, axis=0).max()
    assert extent == pytest.approx(np.ptp(C.tessellate(moulds["omega_2"], "uniform").vertices, axis=0).max(), rel=0.01)
