"""Recipes: every problem located at once; property test that no input gives a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drapecell.core.errors import RecipeError
from drapecell.core.plugins import load_plugins
from drapecell.core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[2]
SKILLS = load_plugins(autoload=True, allow=[]).skills()
DEMO = ROOT / "examples" / "recipes" / "demo_move.yaml"


def problems_of(path: Path) -> list[str]:
    with pytest.raises(RecipeError) as info:
        load_recipe(path, SKILLS)
    return [f"{p.line}:{p.col}: {p.message}" for p in info.value.problems]


def test_the_demo_recipe_validates():
    recipe = load_recipe(DEMO, SKILLS)
    assert recipe.model.cell.robot == "ur10"
    assert len(recipe.step_params) == len(recipe.model.steps) == 3
    assert len(recipe.sha256) == 64


def test_a_recipe_with_several_mistakes_reports_them_all_located():
    found = problems_of(ROOT / "tests" / "data" / "bad_recipe.yaml")
    expected = [
        "5:10: cell.robot: unknown robot 'ur11'",
        "9:24: cell.poses.home.joints_deg: List should have at least 6 items",
        "10:20: cell.poses.up.position",
        "12:9: mould.mesh: no file",
        "13:1: unknown key 'safty' (did you mean 'safety'?)",
        "16:12: unknown skill 'moove' (did you mean 'move'?); known skills: ",
        "19:14: unknown key 'throug' (did you mean 'through'?)",
        "21:56: steps[2].params.speed_fraction",
    ]
    for prefix in expected:
        assert any(p.startswith(prefix) for p in found), (prefix, found)


def test_cross_references_are_checked(tmp_path):
    text = DEMO.read_text().replace("through: [home]", "through: [home, nowhere]")
    path = tmp_path / "r.yaml"
    path.write_text(text)
    found = problems_of(path)
    assert len(found) == 1 and "unknown pose 'nowhere'" in found[0]


def test_yaml_syntax_error_is_located(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\ncell: {id: sim\nsteps: []\n")
    found = problems_of(path)
    assert len(found) == 1 and found[0].startswith("3:") and "YAML" in found[0]


def test_paths_are_relative_to_the_recipe(tmp_path):
    (tmp_path / "moulds").mkdir()
    (tmp_path / "moulds" / "m.stl").write_text("solid m\nendsolid m\n")
    text = DEMO.read_text().replace("safety:", "mould:\n  mesh: moulds/m.stl\nsafety:")
    (tmp_path / "r.yaml").write_text(text)
    recipe = load_recipe(tmp_path / "r.yaml", SKILLS)
    assert recipe.resolve(recipe.model.mould.mesh) == (tmp_path / "moulds" / "m.stl").resolve()


def test_safety_can_only_be_tightened(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text(DEMO.read_text().replace("free_move_tcp_speed_m_s: 0.8", "free_move_tcp_speed_m_s: 3.0"))
    found = problems_of(path)
    assert any("free_move_tcp_speed_m_s" in p and "less than or equal to 1" in p for p in found)


LINES = DEMO.read_text().splitlines()


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    st.lists(
        st.tuples(
            st.integers(0, len(LINES) - 1),
            st.sampled_from(["delete", "dup", "indent", "garble"]),
            st.text(alphabet="abc:[]{}-, 0.9\"'", max_size=6),
        ),
        min_size=1,
        max_size=4,
    )
)
def test_any_edit_gives_a_recipe_or_located_errors_never_a_traceback(tmp_path, edits):
    lines = list(LINES)
    for index, op, noise in edits:
        index %= len(lines)
        if op == "delete":
            lines.pop(index)
        elif op == "dup":
            lines.insert(index, lines[index])
        elif op == "indent":
            lines[index] = "  " + lines[index]
        else:
            lines[index] = lines[index][: len(lines[index]) // 2] + noise
        if not lines:
            lines = [""]
    path = tmp_path / "edited.yaml"
    path.write_text("\n".join(lines) + "\n")
    try:
        load_recipe(path, SKILLS)
    except RecipeError as exc:
        assert exc.problems
        for p in exc.problems:
            assert p.line >= 1 and p.col >= 1 and p.message and "\n" not in p.message
