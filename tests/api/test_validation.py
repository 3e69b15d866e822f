"""``drapecell validate`` (and ``run`` before it starts anything) locates what plugins must offer:
feature ids on the mould, the mounted tool, the selector, driver backends — FILE:LINE:COL, exit 2."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MOULD = ROOT / "examples" / "moulds" / "omega_stringer.ply"


def recipe(tool: str = "roller", backend: str = "sim", params: str = "") -> str:
    return f"""version: 1
name: validation
cell:
  id: sim
  robot: ur10
  tool: {tool}
  drivers:
    - {{kind: cobot, name: arm, backend: {backend}}}
mould:
  mesh: {MOULD}
  pose: {{position: [-0.55, -0.3, 0.0], rpy_deg: [0, 0, 90]}}
steps:
  - skill: auto_drape
    params: {{{params}}}
"""


CASES = {
    "edge": (recipe(params="features: [edge-0, edge-99]"), 14, r"steps\[0\]\.params\.features\[1\]: the mould has no feature 'edge-99'"),
    "tool": (recipe(tool="spatulaa"), 6, r"cell\.tool: no tool 'spatulaa' is offered by any tool plugin"),
    "selector": (recipe(params="selector: rulez"), 14, r"steps\[0\]\.params\.selector: no tool selector 'rulez'"),
    "backend": (recipe(backend="ur_rdte"), 8, r"cell\.drivers\[0\]\.backend: no cobot driver backend 'ur_rdte' is installed"),
}


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "400"}
    return subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", *args], capture_output=True, text=True, cwd=cwd, env=env, timeout=300
    )


def test_validate_locates_unknown_feature_tool_selector_and_backend(tmp_path):
    paths = {}
    for name, (text, _, _) in CASES.items():
        paths[name] = tmp_path / f"{name}.yaml"
        paths[name].write_text(text)
    done = cli("validate", *map(str, paths.values()), cwd=tmp_path)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "Traceback" not in done.stderr
    lines = done.stderr.splitlines()
    for name, (_, line, message) in CASES.items():
        pattern = re.compile(rf"^{re.escape(str(paths[name]))}:{line}:\d+: {message}")
        assert any(pattern.match(x) for x in lines), (name, lines)
    # one location style: no ``steps.0.`` anywhere
    assert not any(re.search(r"steps\.\d", x) for x in lines)


def test_run_refuses_an_unknown_feature_before_anything_starts(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text(CASES["edge"][0])
    done = cli("run", str(path), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert done.returncode == 2, done.stdout + done.stderr
    assert re.search(r":14:\d+: steps\[0\]\.params\.features\[1\]", done.stderr)
    assert not (tmp_path / "runs").exists()  # no run record: no driver, no monitor was started


def test_a_plugin_raising_in_its_check_is_named(tmp_path, monkeypatch):
    from drapecell.core.plugins import load_plugins
    from drapecell.core.recipe import load_recipe
    from drapecell.core.errors import RecipeError

    host = load_plugins()
    skill = host.skills()["auto_drape"]

    def broken(params, ctx):
        raise KeyError("oops")

    monkeypatch.setattr(skill, "check", broken, raising=False)
    path = tmp_path / "r.yaml"
    path.write_text(recipe())
    with pytest.raises(RecipeError) as caught:
        load_recipe(path, host=host)
    (problem,) = caught.value.problems
    assert problem.line == 13 and "plugin 'skill_auto_drape' raised KeyError in the check of skill 'auto_drape'" in problem.message


def test_features_are_extracted_once_and_reused_by_planning(tmp_path):
    from drapecell.core.planning import load_mould
    from drapecell.core.plugins import load_plugins
    from drapecell.core.recipe import load_recipe

    path = tmp_path / "r.yaml"
    path.write_text(recipe(params="features: [edge-0]"))
    loaded = load_recipe(path, host=load_plugins())
    assert loaded.mould_context is not None and loaded.mould_context._features is not None
    assert load_mould(loaded) is loaded.mould_context


def test_a_plugin_raising_while_planning_is_named(tmp_path):
    from typing import ClassVar

    import numpy as np

    from drapecell.api import Params as NoParams
    from drapecell.api import PlanningError, hookimpl
    from drapecell.core.planning import plan_steps
    from drapecell.core.plugins import PluginRecord, load_plugins
    from drapecell.core.recipe import load_recipe

    class Broken:
        name: ClassVar[str] = "broken"
        Params: ClassVar[type[NoParams]] = NoParams

        def plan(self, ctx, params):
            return {}["missing"]

        def execute(self, plan, cell, control):
            raise AssertionError("never executed")

    class Plugin:
        @hookimpl
        def drapecell_register_skills(self):
            return [Broken()]

    host = load_plugins()
    host.register_module("broken_skill", Plugin(), PluginRecord("broken_skill", "test", "test", "0"))
    path = tmp_path / "r.yaml"
    path.write_text("version: 1\nname: b\ncell:\n  drivers:\n    - {kind: cobot, name: arm, backend: sim}\nsteps:\n  - skill: broken\n")
    recipe = load_recipe(path, host=host)
    with pytest.raises(PlanningError, match=r"step 0 \(broken\): plugin 'broken_skill' raised KeyError while planning"):
        plan_steps(recipe, {"arm": np.zeros(6)}, host)


def test_a_mould_that_cannot_be_read_is_reported_at_its_mesh_not_against_the_plugin(tmp_path):
    from drapecell.core.errors import RecipeError
    from drapecell.core.plugins import load_plugins
    from drapecell.core.recipe import load_recipe

    bad = tmp_path / "bad.ply"
    bad.write_text("ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    path = tmp_path / "r.yaml"
    path.write_text(recipe(params="features: [edge-0]").replace(str(MOULD), str(bad)))
    with pytest.raises(RecipeError) as caught:
        load_recipe(path, host=load_plugins())
    (problem,) = caught.value.problems
    assert problem.line == 10 and problem.message.startswith("mould.mesh: ") and "plugin" not in problem.message
