"""A solid STEP is draped on the skin a person names: refused without one, the corpus mould's own
features with ``drape_side: +z``, the flat base with ``-z``, and a located error for bad values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drapecell.core.errors import MeshError, RecipeError
from drapecell.core.geometry import corpus as C
from drapecell.core.geometry.drape_side import check_within, parse_direction
from drapecell.core.geometry.features import extract_features
from drapecell.core.geometry.mesh import load_mesh


@pytest.fixture(scope="module")
def hat(tmp_path_factory):
    m = next(x for x in C.corpus(0) if x.name == "hat_0")
    path = tmp_path_factory.mktemp("solid") / "hat_0.solid.step"
    C.write_solid_step(m, path)
    return m, path


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from("xyz"), st.sampled_from(["", "+", "-"]))
def test_axis_names_are_unit_axes(axis, sign):
    v = parse_direction(f"{sign}{axis}")
    expected = np.zeros(3)
    expected["xyz".index(axis)] = -1.0 if sign == "-" else 1.0
    assert np.array_equal(v, expected)


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-6))
def test_three_numbers_are_normalised(v):
    d = parse_direction(v)
    assert math.isclose(float(np.linalg.norm(d)), 1.0, rel_tol=1e-9)
    assert float(d @ np.asarray(v)) > 0


@pytest.mark.parametrize("bad", ["up", "+w", "zz", "", [0, 0, 0], [1, 2], [0, float("nan"), 1], "1,2"])
def test_what_is_not_a_direction_is_refused(bad):
    with pytest.raises(ValueError, match="drape side"):
        parse_direction(bad)


@pytest.mark.parametrize("bad", [0.0, -5.0, 180.0, float("inf")])
def test_angles_that_select_nothing_or_everything_are_refused(bad):
    with pytest.raises(ValueError, match="drape_within_deg"):
        check_within(bad)


def test_a_solid_is_refused_with_how_to_choose_the_side(hat):
    _, path = hat
    with pytest.raises(MeshError, match=r"is a solid .*drape_side: \+z"):
        load_mesh(path)


def test_the_upward_skin_of_a_solid_is_the_mould(hat):
    m, path = hat
    mesh = load_mesh(path, drape_side="+z")
    assert "9 of 14 faces" in mesh.notes[0]
    feats = extract_features(mesh)
    truth = sorted((e["kind"], e["radius_m"]) for e in m.truth()["edges"])
    got = sorted((e.kind, e.radius_m) for e in feats.edges)
    assert [k for k, _ in got] == [k for k, _ in truth]
    for (_, r), (_, t) in zip(got, truth):
        assert abs(r - t) <= 0.01 * t
    for e in feats.edges:
        assert abs(math.degrees(e.bend_angle_rad) - 90.0) <= 1.0
    assert len(feats.areas) == len(m.truth()["areas"])
    # the skin's normals point up, towards the ply
    normals, area = mesh.face_normals()
    assert float((normals[:, 2] * area).sum()) > 0


def test_the_downward_skin_is_the_flat_base(hat):
    _, path = hat
    mesh = load_mesh(path, drape_side="-z")
    feats = extract_features(mesh)
    assert not feats.edges and [a.kind for a in feats.areas] == ["flat"]
    normals, _ = mesh.face_normals()
    assert (normals[:, 2] < -0.99).all()


def test_bad_values_and_a_sheet_are_one_line_errors(hat, tmp_path):
    _, path = hat
    with pytest.raises(MeshError, match=r"hat_0\.solid\.step: drape side 'up' is not a direction"):
        load_mesh(path, drape_side="up")
    with pytest.raises(MeshError, match=r"drape_within_deg 0 must be"):
        load_mesh(path, drape_side="+z", drape_within_deg=0)
    sheet = tmp_path / "hat_0.step"
    C.write_step(next(x for x in C.corpus(0) if x.name == "hat_0"), sheet)
    with pytest.raises(MeshError, match="this file is a surface"):
        load_mesh(sheet, drape_side="+z")


def test_a_recipe_locates_a_bad_drape_side(hat, tmp_path):
    from drapecell.core.plugins import load_plugins
    from drapecell.core.recipe import load_recipe

    _, path = hat
    recipe = tmp_path / "r.yaml"
    recipe.write_text(
        "version: 1\nname: solid\ncell:\n  id: sim\n  robot: ur10\n  tool: roller\n  drivers:\n"
        "    - {kind: cobot, name: arm, backend: sim}\n"
        f"mould:\n  mesh: {path}\n  drape_side: upwards\n"
        "steps:\n  - skill: auto_drape\n"
    )
    with pytest.raises(RecipeError) as caught:
        load_recipe(recipe, host=load_plugins())
    (problem,) = [p for p in caught.value.problems if p.message.startswith("mould.")]
    assert (problem.line, problem.col) == (11, 15) and problem.message.startswith(
        "mould.drape_side: drape side 'upwards' is not a direction"
    )
