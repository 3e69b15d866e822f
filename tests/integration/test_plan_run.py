"""`drapecell run --plan DIR` executes the reviewed plan; an unchanged recipe's second run takes its
plan from the cache; a plan made from other inputs is refused with one line, before anything starts."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`

DEMO = ROOT / "examples" / "recipes" / "demo_move.yaml"


def cli(*args: str, cwd: Path, timeout: float = 400) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drapecell.core.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def run_dirs(runs: Path) -> list[Path]:
    return sorted((d for d in runs.iterdir() if d.is_dir()), key=lambda d: d.stat().st_mtime)


def executed_ids(run_dir: Path) -> list[str]:
    ids = np.load(run_dir / "executed_arm.npz")["trajectory_id"]
    return list(dict.fromkeys(str(i) for i in ids if i))


def test_the_reviewed_plan_is_the_plan_that_runs_and_a_second_run_uses_the_cache(tmp_path, private_plan_cache):
    recipe = tmp_path / "demo.yaml"
    recipe.write_text(DEMO.read_text())
    planned = cli("plan", str(recipe), "--out", str(tmp_path / "plan"), cwd=tmp_path)
    assert planned.returncode == 0, planned.stdout + planned.stderr
    from drapecell.core.plan_file import read_manifest

    manifest = read_manifest(tmp_path / "plan")
    assert list(private_plan_cache.glob("*.drapecell")) == [private_plan_cache / f"{manifest.key}.drapecell"]

    with_plan = cli("run", str(recipe), "--plan", str(tmp_path / "plan"), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert with_plan.returncode == 0, with_plan.stdout + with_plan.stderr
    (first,) = run_dirs(tmp_path / "runs")
    source = next(e for e in events(first) if e["event"] == "plan_source")
    assert source["source"].startswith("plan file ") and source["key"] == manifest.key
    progress = [e for e in events(first) if e["event"] == "executing_progress"]
    assert [(e["step"], e["done"], e["total"]) for e in progress] == [(0, 1, 1), (1, 1, 1), (2, 1, 1)]

    # the trajectories that ran are the plan file's, by id and sample for sample
    import zipfile

    from drapecell.core.plan_file import loads_plans
    from drapecell.core.planning import PlanScene
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for

    host = plugin_host_for(recipe)
    with zipfile.ZipFile(tmp_path / "plan" / "plan.drapecell") as z:
        plans = loads_plans(z.read("plans.pickle"), PlanScene.of(load_recipe(recipe, host=host), host))
    assert executed_ids(first) == [p.trajectories[0].id for p in plans]
    recorded = np.load(first / "planned_step1.npz")
    assert np.array_equal(recorded["q0"], plans[1].trajectories[0].q)

    again = cli("run", str(recipe), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert again.returncode == 0, again.stdout + again.stderr
    second = run_dirs(tmp_path / "runs")[-1]
    source = next(e for e in events(second) if e["event"] == "plan_source")
    assert source["source"].startswith("plan cache ") and "planning_progress" not in {e["event"] for e in events(second)}
    assert executed_ids(second) == executed_ids(first)


def test_a_plan_made_from_another_recipe_is_refused_with_one_line_naming_it(tmp_path):
    recipe = tmp_path / "demo.yaml"
    recipe.write_text(DEMO.read_text())
    planned = cli("plan", str(recipe), "--out", str(tmp_path / "plan"), "--no-plan-cache", cwd=tmp_path)
    assert planned.returncode == 0, planned.stdout + planned.stderr
    recipe.write_text(DEMO.read_text().replace("speed_fraction: 0.6}", "speed_fraction: 0.5}", 1))
    refused = cli("run", str(recipe), "--plan", str(tmp_path / "plan"), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert refused.returncode == 2, refused.stdout + refused.stderr
    lines = refused.stderr.strip().splitlines()
    assert len(lines) == 1 and "the plan was made from another recipe than the present one" in lines[0], lines
    assert "Traceback" not in refused.stderr and not (tmp_path / "runs").exists()
