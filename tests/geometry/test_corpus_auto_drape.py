"""auto_drape with the combined tool planned on a corpus mould the examples do not have, read from
its STEP file as a recipe names it (`mould: {mesh: part.step}`): something is draped, every
feature the robot is given is covered by the planned strokes, and every other feature is reported
with the reason. Planning takes minutes on a loaded 2-core machine, hence ``slow``."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from drapecell.core.geometry import corpus as C

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "skills"))

# the L profile's 0.33 m length along the base y axis, in front of the arm (toward -x), below the flange
POSE = "{position: [-0.62, -0.15, -0.1], rpy_deg: [0, 0, 0]}"


@pytest.mark.slow
def test_auto_drape_plans_a_corpus_mould_from_step_and_covers_what_it_is_given(tmp_path):
    from helpers import host

    from drapecell.core.planning import PlanScene, initial_joints
    from drapecell.core.recipe import load_recipe

    mould = next(m for m in C.corpus(0) if m.name == "l_0")
    step = tmp_path / "l_0.step"
    C.write_step(mould, step)
    recipe_path = tmp_path / "recipe.yaml"
    recipe_path.write_text(
        f"""version: 1
name: corpus-l-0
cell:
  id: sim
  robot: ur10
  tool: combined
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: {step}
  pose: {POSE}
steps:
  - skill: auto_drape
"""
    )
    recipe = load_recipe(recipe_path, host=host())
    ctx = PlanScene.of(recipe, host()).context(0, "arm", initial_joints(recipe))
    features = {f.id for f in ctx.mould.features().all()}
    assert len(features) >= 3  # the L's two flats and its fillet
    plan = host().skills()["auto_drape"].plan(ctx, recipe.step_params[0])
    planned = {o["feature"] for o in plan.metrics["order"]}
    assert planned and plan.strokes
    assert not plan.summary.startswith("nothing draped")
    coverage = plan.metrics["planned_coverage"]
    assert set(coverage) == planned
    assert all(c >= 0.99 for c in coverage.values()), coverage
    # every feature is accounted for: draped, for another tool, or for the person with a reason
    others = {o["feature"] for o in plan.metrics["other_tool"]} | {o["feature"] for o in plan.metrics["human"]}
    assert planned | others == features
    assert all(o["reason"] for o in plan.metrics["human"] + plan.metrics["other_tool"])


# placed as bench/bench_corpus_auto_drape.py's rule places them (longer side along the base y axis,
# the footprint's centre 0.62 m in front of the arm, the lowest point 0.3 m below its base)
BORDER_CASES = {
    # a hat's wall from a CAD-style STL: narrower than the stamp, above a fillet the person drapes
    "hat_1:cad:area-1": "{position: [-0.7223, -0.1480, -0.3000], rpy_deg: [0, 0, 0]}",
    # a C channel's floor from STEP: its border with the fillets the person drapes jagged
    "c_3:step:area-2": "{position: [-0.6502, -0.1737, -0.3000], rpy_deg: [0, 0, 0]}",
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BORDER_CASES))
def test_an_area_beside_a_feature_for_the_person_is_planned_whole(tmp_path, case):
    from helpers import host

    from drapecell.core.geometry.mesh import Mesh, save_mesh
    from drapecell.core.planning import PlanScene, initial_joints
    from drapecell.core.recipe import load_recipe

    name, form, area = case.split(":")
    mould = next(m for m in C.corpus(0) if m.name == name)
    if form == "step":
        path, units = tmp_path / f"{name}.step", ""
        C.write_step(mould, path)
    else:  # as the corpus writes it: millimetres
        mesh = C.tessellate(mould, form, seed=0)
        path, units = tmp_path / f"{name}.{form}.stl", "  units: mm\n"
        save_mesh(Mesh(mesh.vertices * 1000.0, mesh.faces, mesh.name), path)
    recipe_path = tmp_path / "recipe.yaml"
    recipe_path.write_text(
        f"version: 1\nname: corpus-border\ncell:\n  id: sim\n  robot: ur10\n  tool: combined\n"
        f"  drivers:\n    - {{kind: cobot, name: arm, backend: sim}}\n  initial_joints_deg: [0, -90, 90, -90, -90, 0]\n"
        f"mould:\n  mesh: {path}\n{units}  pose: {BORDER_CASES[case]}\nsteps:\n  - skill: auto_drape\n    params: {{features: [{area}]}}\n"
    )
    recipe = load_recipe(recipe_path, host=host())
    ctx = PlanScene.of(recipe, host()).context(0, "arm", initial_joints(recipe))
    plan = host().skills()["auto_drape"].plan(ctx, recipe.step_params[0])
    assert [o["feature"] for o in plan.metrics["order"]] == [area]
    assert plan.metrics["planned_coverage"] == {area: 1.0}, plan.summary
