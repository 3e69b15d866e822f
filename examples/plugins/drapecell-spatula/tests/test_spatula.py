"""The spatula, installed from outside drapecell: auto_drape drapes the sharp corner the built-in
rules give to the person, with 100 % executed coverage."""

from __future__ import annotations

import pytest

from drapecell_spatula.mould import write_corner_mould


def recipe(mesh, selector: str = "rules+spatula") -> str:
    return f"""version: 1
name: spatula-corner
cell:
  id: sim
  robot: ur10
  tool: spatula
  sim_speed: 10
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: {mesh}
  pose: {{position: [-0.6, -0.2, 0.0], rpy_deg: [0, 0, 90]}}
steps:
  - skill: auto_drape
    params: {{selector: {selector}}}
"""


@pytest.fixture
def mesh(tmp_path):
    return write_corner_mould(tmp_path / "corner.ply")


def test_the_built_in_rules_give_the_corner_to_the_person(drapecell, mesh):
    planned = drapecell.plan(recipe(mesh, selector="rules"))
    assert planned.plans[0].trajectories == []
    assert [p["feature"] for p in planned.metrics()["human"]] == ["edge-0"]
    assert planned.plans[0].summary.startswith("nothing draped by the robot")


def test_auto_drape_plans_the_corner_with_the_spatula(drapecell, mesh):
    planned = drapecell.plan(recipe(mesh))
    metrics = planned.metrics()
    assert [o["feature"] for o in metrics["order"]] == ["edge-0"] and metrics["faces"] == ["spatula"]
    assert metrics["planned_coverage"]["edge-0"] == 1.0
    assert 0 < metrics["planned_peak_force_n"] <= 40.0


def test_the_corner_is_draped_end_to_end_with_full_executed_coverage(drapecell, mesh):
    run = drapecell.run(recipe(mesh))
    assert run.returncode == 0 and run.status == "succeeded", run.output[-3000:]
    metrics = run.step_metrics(0)
    assert metrics["coverage"]["edge-0"] == 1.0
    assert 0 < metrics["peak_force_n"] <= 40.0
    assert run.planned_metrics(0)["order"][0]["face"] == "spatula"
