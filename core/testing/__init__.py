"""Test helpers for plugin authors: plan a recipe against the simulated cell, or run it end to end.

In a plugin's tests (``conftest.py``: ``pytest_plugins = ["drapecell.testing"]``) the ``drapecell``
fixture gives a :class:`Drapecell` working in the test's ``tmp_path``, as pytest's ``pytester``
does for pytest plugins::

    def test_my_skill_plans(drapecell):
        planned = drapecell.plan(RECIPE_TEXT)       # validated and planned, no cell, nothing moves
        assert planned.plans[0].trajectories

    def test_my_skill_runs(drapecell):
        run = drapecell.run(RECIPE_TEXT)            # `drapecell run`: sim drivers, safety monitor, record
        assert run.status == "succeeded", run.output

The recipe is checked exactly as ``drapecell validate`` checks it (a problem raises
``RecipeError`` with FILE:LINE:COL lines), planned as ``drapecell plan`` plans it, and run as a user
runs it, in its own process, so what a test sees is what a user gets.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

RUN_TIMEOUT_S = 600.0


@dataclass
class PlannedRecipe:
    """A recipe validated and every step planned (as ``drapecell plan`` does, without pictures)."""

    recipe: Any  # drapecell.core.recipe.Recipe
    plans: list[Any]  # one drapecell.api.Plan per step
    host: Any = field(repr=False)  # the plugin host that offered the skills, tools, selectors

    def metrics(self, index: int = 0) -> dict[str, Any]:
        return self.plans[index].metrics


@dataclass
class RunResult:
    """What ``drapecell run`` left: its exit code and output, and the run record read back."""

    returncode: int
    output: str  # stdout then stderr
    run_dir: Path | None
    summary: dict[str, Any]
    events: list[dict[str, Any]]

    @property
    def status(self) -> str:
        return str(self.summary.get("status", "no run record"))

    def events_named(self, name: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("event") == name]

    def step_metrics(self, index: int = 0) -> dict[str, Any]:
        """The executed step's metrics (coverage, forces …) from its ``step_finished`` event."""
        for event in self.events_named("step_finished"):
            if event.get("index") == index:
                return event.get("metrics") or {}
        raise KeyError(f"step {index} did not finish; status {self.status}: {self.output[-2000:]}")

    def planned_metrics(self, index: int = 0) -> dict[str, Any]:
        """The step's plan metrics, as recorded in ``events.jsonl`` before it ran."""
        for event in self.events_named("step_ready"):
            if event.get("index") == index:
                return event.get("metrics") or {}
        raise KeyError(f"step {index} was not planned; status {self.status}")


def load_host(autoload: bool = True, allow: list[str] | None = None) -> Any:
    from drapecell.core.plugins import load_plugins

    return load_plugins(autoload=autoload, allow=allow)


def validate_recipe(path: Path, host: Any = None) -> Any:
    """The recipe as ``drapecell validate`` checks it; raises RecipeError with every problem."""
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for

    return load_recipe(Path(path), host=host if host is not None else plugin_host_for(Path(path)))


def plan_recipe(path: Path, host: Any = None) -> PlannedRecipe:
    """Validate and plan every step from the cell's initial joints, as ``drapecell plan`` does."""
    from drapecell.core.planning import initial_joints, plan_steps
    from drapecell.core.runtime import plugin_host_for

    host = host if host is not None else plugin_host_for(Path(path))
    recipe = validate_recipe(path, host)
    q0 = initial_joints(recipe)
    arms = {d.name: q0 for d in recipe.model.cell.drivers if d.kind == "cobot"}
    return PlannedRecipe(recipe, plan_steps(recipe, arms, host), host)


def run_recipe(path: Path, runs_dir: Path, *, timeout_s: float = RUN_TIMEOUT_S, env: dict[str, str] | None = None) -> RunResult:
    """``drapecell run`` of ``path`` in its own process (sim drivers and the safety monitor started
    by it, on loopback), then its run record under ``runs_dir`` read back."""
    runs_dir = Path(runs_dir)
    done = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(path), "--runs-dir", str(runs_dir)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env={**os.environ, **(env or {})},
    )
    output = done.stdout + done.stderr
    runs = sorted(runs_dir.iterdir()) if runs_dir.is_dir() else []
    run_dir = runs[-1] if runs else None
    summary: dict[str, Any] = {}
    events: list[dict[str, Any]] = []
    if run_dir is not None:
        if (run_dir / "summary.json").is_file():
            summary = json.loads((run_dir / "summary.json").read_text())
        if (run_dir / "events.jsonl").is_file():
            events = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines() if line.strip()]
    return RunResult(done.returncode, output, run_dir, summary, events)


class Drapecell:
    """Recipes written, validated, planned and run inside one test's folder."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._count = 0

    def write_recipe(self, text: str, name: str | None = None) -> Path:
        self._count += 1
        path = self.path / (name or f"recipe{self._count}.yaml")
        path.write_text(text, encoding="utf-8")
        return path

    def validate(self, text: str) -> Any:
        return validate_recipe(self.write_recipe(text))

    def plan(self, text: str) -> PlannedRecipe:
        return plan_recipe(self.write_recipe(text))

    def run(self, text: str, *, timeout_s: float = RUN_TIMEOUT_S) -> RunResult:
        path = self.write_recipe(text)
        return run_recipe(path, self.path / f"runs-{path.stem}", timeout_s=timeout_s)


@pytest.fixture
def drapecell(tmp_path: Path) -> Drapecell:
    """A :class:`Drapecell` working in this test's ``tmp_path``."""
    return Drapecell(tmp_path)
