"""Planning the edge-panel drapes: waves chosen as the paper found, every cup landing on its
target, every limit kept; and a quality report that fails when the cups are off."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from drapecell.core.draping.quality import assess
from drapecell.core.draping.tool_kinematics import cup_positions
from drapecell.core.draping.waves import plan_wave, strategy_for
from drapecell.core.planning import initial_joints, plan_steps
from drapecell.core.recipe import load_recipe
from drapecell.core.runtime import plugin_host_for

RECIPES = Path(__file__).resolve().parents[2] / "examples" / "recipes"


def test_strategy_follows_the_fibre_angle_as_flexdraper_found():
    assert strategy_for(0.0) == strategy_for(math.radians(90)) == strategy_for(math.radians(-5)) == "square"
    assert strategy_for(math.radians(45)) == strategy_for(math.radians(-45)) == strategy_for(math.radians(30)) == "skewed"


def test_square_wave_rings_spread_from_the_highest_cup_and_skewed_front_leaves_no_cup_behind():
    rc = np.array([(r, c) for r in range(4) for c in range(10)])
    xy = np.c_[rc[:, 1] * 0.11, -rc[:, 0] * 0.11]
    touch = 0.04 + 0.001 * ((rc[:, 1] - 4.5) ** 2 + (rc[:, 0] - 1.5) ** 2)  # a dome: centre cups highest
    square = plan_wave("square", rc, xy, touch, 0.11, 0.1, 0.0)
    assert touch[square.first_cup] == touch.min()
    ring = np.max(np.abs(rc - rc[square.first_cup]), axis=1)
    assert np.allclose(square.touchdown_s, ring * 1.1)
    skewed = plan_wave("skewed", rc, xy, touch, 0.11, 0.1, math.radians(45))
    r, c = rc[skewed.first_cup]
    assert r in (0, 3) and c in (0, 9)  # a corner
    assert skewed.touchdown_s.min() == 0.0 and np.count_nonzero(skewed.touchdown_s == 0.0) == 1
    assert math.isclose(abs(math.degrees(skewed.front_angle_rad)) % 90, 45.0)


@pytest.fixture(scope="module")
def plans():
    out = {}
    for name in ("edge_panel_0_90", "edge_panel_pm45"):
        path = RECIPES / f"{name}.yaml"
        host = plugin_host_for(path)
        recipe = load_recipe(path, host.skills())
        out[name] = plan_steps(recipe, {"arm": initial_joints(recipe)}, host)[0]
    return out


def test_both_recipes_plan_valid_motions_with_cups_on_target(plans):
    assert plans["edge_panel_0_90"].design.wave.strategy == "square"
    assert plans["edge_panel_pm45"].design.wave.strategy == "skewed"
    for plan in plans.values():
        d = plan.design
        # touchdown strokes put every active cup on its r_mold target (planned tool pose and tilts)
        planned = cup_positions(d.layout, plan.robot.fk(d.q_hover), d.preshape.touch, d.preshape.axes)[d.active]
        assert np.abs(planned - d.targets).max() < 1e-4
        # the wave ends with every active cup on the mould and its suction released at landing
        wave = d.grid[1]
        assert np.allclose(wave.stroke[-1], d.preshape.touch)
        released = sorted(c for _, cups, on in wave.suction for c in cups if not on)
        assert released == sorted(np.flatnonzero(d.active).tolist())
        for at, cups, _ in wave.suction:
            assert np.allclose(wave.stroke[at, cups], d.preshape.touch[cups])  # released once down
        # preshape holds the ply the clearance above the mould
        assert np.allclose(d.preshape.touch[d.active] - d.preshape.pre[d.active], 0.02)
        assert plan.metrics["design"]["cells_over_locking"] == 0


def test_quality_report_fails_a_misplaced_drape(plans):
    d = plans["edge_panel_0_90"].design
    r = d.request
    ok = assess(d.net, d.surface, r.outline, r.reference, d.cup_uv, d.targets, d.targets, r.locking_angle_rad)
    assert ok.ok and ok.contour_offset_max_mm < 1e-6
    shifted = assess(d.net, d.surface, r.outline, r.reference, d.cup_uv, d.targets, d.targets + [0.003, 0, 0], r.locking_angle_rad)
    assert not shifted.contour_ok and shifted.contour_offset_max_mm == pytest.approx(3.0, abs=0.1)
    # turning the ply by 5° about its centre shifts its ends by 26 mm and turns the fibres by 5°
    c, s = math.cos(math.radians(5)), math.sin(math.radians(5))
    centre = d.targets.mean(axis=0)
    turned = (d.targets - centre) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) + centre
    report = assess(d.net, d.surface, r.outline, r.reference, d.cup_uv, d.targets, turned, r.locking_angle_rad)
    assert not report.fibre_ok and report.fibre_angle_error_max_deg == pytest.approx(5.0, abs=0.5)


def test_the_plans_grid_motions_are_checked_as_the_driver_will_and_a_bad_one_is_named(plans):
    from dataclasses import replace

    plan = plans["edge_panel_0_90"]
    checks = plan.device_checks()
    assert [c["motion"] for c in checks] == [m.name for m in plan.design.grid] and all(c["ok"] for c in checks)
    pre, wave, lift = [replace(m, stroke=m.stroke.copy(), suction=list(m.suction)) for m in plan.design.grid]
    pre.suction.append((len(pre.stroke), [0], True))  # after its last sample
    wave.stroke[len(wave.stroke) // 2, 3] = plan.design.model.stroke_m + 0.01  # past the actuator's end
    lift.stroke += 0.002  # no longer starts where the wave ends
    bad = replace(plan, design=replace(plan.design, grid=[pre, wave, lift]))
    problems = {c["motion"]: c["problem"] for c in bad.device_checks() if not c["ok"]}
    assert set(problems) == {pre.name, wave.name, lift.name}
    assert "suction event at sample" in problems[pre.name]
    assert "outside the stroke" in problems[wave.name] and "[3]" in problems[wave.name]
    assert f"from where {wave.name} ended" in problems[lift.name]
    assert plan.device_checks() == checks  # the plan itself untouched
