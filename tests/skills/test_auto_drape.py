"""auto_drape on the omega stringer: which features the mounted tool gets, in which order, what is
left and why (plan only), and the order and assignment rules on the selector's decisions."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drapecell.core.selection import Decision
from drapecell.plugins.tools import combined, roller
from drapecell.skills.auto_drape import Job, assign, drape_order


@pytest.fixture(scope="module")
def omega_roller_plan(tmp_path_factory):
    from helpers import context

    skills, recipe, ctx = context(tmp_path_factory.mktemp("omega"), "omega_stringer", "roller")
    return ctx, skills["auto_drape"].plan(ctx, recipe.step_params[0])


def test_roller_mounted_does_the_inside_fillets_and_reports_the_rest(omega_roller_plan):
    ctx, plan = omega_roller_plan
    selection = ctx.selectors["rules"].select(ctx.mould.features(), ctx.tools, ctx.material)
    for_roller = {d.feature_id for d in selection.decisions if d.tool == "roller"}
    assert for_roller == {"edge-0", "edge-3"}
    assert {o["feature"] for o in plan.metrics["order"]} == for_roller
    assert set(plan.assignments.values()) == {"roller"}
    # every other feature is reported, naming the tool it needs
    other = {o["feature"]: o for o in plan.metrics["other_tool"]}
    assert set(other) == {d.feature_id for d in selection.decisions} - for_roller
    assert all(o["tool"] in o["reason"] and "roller" in o["reason"] for o in other.values())
    assert plan.metrics["human"] == []
    assert plan.metrics["planned_coverage"] == {"edge-0": 1.0, "edge-3": 1.0}
    assert plan.metrics["min_body_clearance_m"] >= 0.0
    assert 10.0 <= plan.metrics["planned_peak_force_n"] <= 60.0
    # strokes are in the plan's order, each feature's strokes together, chained start to end
    features = [s.feature_id for s in plan.strokes]
    assert features == sorted(features, key=[o["feature"] for o in plan.metrics["order"]].index)
    for a, b in zip(plan.trajectories, plan.trajectories[1:]):
        assert np.allclose(a.q[-1], b.q[0], atol=1e-9)


def test_every_trajectory_passes_the_preview_validation(omega_roller_plan):
    from drapecell.core.motion.validate import validate_trajectory
    from drapecell.core.robot import RobotModel

    ctx, plan = omega_roller_plan
    for k, (traj, extra) in enumerate(zip(plan.trajectories, plan.validation)):
        robot = RobotModel(ctx.robot.name, ctx.robot.urdf, T_flange_tcp=plan.tcp_of(k, ctx.tools))
        assert validate_trajectory(traj, robot.limits, robot=robot, **extra).ok


class _F:
    """A stand-in feature with what the order needs (an edge: polylines and a length)."""

    def __init__(self, fid, centre, kind="inside"):
        self.id, self.length_m, self.kind = fid, 0.1, kind
        self.polylines = [np.array([centre, centre])]


def _planners():
    from helpers import host

    return host().offered("feature_planner")


def _decision(fid, kind, tool, alternative=None):
    return Decision(fid, "x", tool, kind, f"{kind} fits", [], alternative)


def test_order_is_areas_first_then_centre_outwards(omega_roller_plan):
    ctx, _ = omega_roller_plan
    feats = ctx.mould.features()
    jobs = [Job(f, _decision(f.id, "stamp", "stamp"), "stamp", "stamp") for f in feats.all()]
    ordered = drape_order(jobs, np.zeros(3))
    kinds = ["area" if j.feature.id.startswith("area") else "edge" for j in ordered]
    assert kinds == sorted(kinds)  # all areas before all edges
    near = [_F("edge-b", [0.3, 0.0, 0.0]), _F("edge-a", [0.1, 0.0, 0.0]), _F("edge-c", [0.0, -0.5, 0.0])]
    ordered = drape_order([Job(f, _decision(f.id, "roller", "roller"), "roller", "roller") for f in near], np.zeros(3))
    assert [j.feature.id for j in ordered] == ["edge-a", "edge-b", "edge-c"]


def test_assignment_with_combined_switches_faces_and_with_single_tool_reports_the_rest():
    kinds = {"e0": "inside", "e1": "outside", "a0": "flat", "a1": "double_curved", "a2": "double_curved"}
    feats = {k: _F(k, [0, 0, 0], kinds[k]) for k in ("e0", "e1", "a0", "a1", "a2")}
    planners = _planners()
    decisions = [
        _decision("e0", "roller", "roller", "combined.roller"),
        _decision("e1", "squeegee", "squeegee", "combined.squeegee"),
        _decision("a0", "stamp", "stamp", "combined.stamp"),
        _decision("a1", "human", "human"),
        _decision("a2", "suction_grid", "suction_grid"),
    ]
    jobs, other, person = assign(decisions, combined(), feats, planners)
    assert {j.feature.id: j.face_name for j in jobs} == {"e0": "combined.roller", "e1": "combined.squeegee", "a0": "combined.stamp"}
    assert [o["feature"] for o in other] == ["a2"] and [p["feature"] for p in person] == ["a1"]
    # a combined face that fails the selector's checks (no alternative) is not done with the combined tool
    jobs, other, _ = assign([_decision("e0", "roller", "roller", None)], combined(), feats, planners)
    assert not jobs and other[0]["feature"] == "e0"
    jobs, other, person = assign(decisions, roller(), feats, planners)
    assert [j.feature.id for j in jobs] == ["e0"]
    assert {o["feature"] for o in other} == {"e1", "a0", "a2"} and [p["feature"] for p in person] == ["a1"]


def test_a_feature_of_a_kind_its_planner_does_not_drape_goes_to_the_person_with_the_reason():
    feats = {"e0": _F("e0", [0, 0, 0], "outside")}
    jobs, other, person = assign([_decision("e0", "roller", "roller")], roller(), feats, _planners())
    assert not jobs and not other
    assert "roller planner drapes only inside features, not outside" in person[0]["reason"]


def test_a_tool_kind_without_a_planner_is_not_planned_but_reported():
    feats = {"e0": _F("e0", [0, 0, 0], "inside")}
    jobs, other, person = assign([_decision("e0", "spatula", "spatula")], roller(), feats, _planners())
    assert not jobs and not person and other[0]["feature"] == "e0"


@pytest.mark.slow
def test_omega_stringer_auto_drape_recipe_runs_end_to_end(tmp_path):
    """`drapecell run` of the example recipe (sim 20× real time): succeeded, both fillets covered
    100 % by the executed motion, forces near the asked 25 N, body clear, the picture recorded."""
    from helpers import MOULDS, ROOT

    text = (ROOT / "examples" / "recipes" / "omega_stringer_auto_drape.yaml").read_text()
    text = text.replace("sim_speed: 10", "sim_speed: 20").replace("../moulds/", f"{MOULDS}/")
    recipe = tmp_path / "omega_auto.yaml"
    recipe.write_text(text)
    run, metrics = run_recipe(recipe, tmp_path, timeout_s=240)
    assert metrics["coverage"] == {"edge-0": 1.0, "edge-3": 1.0}
    for f in metrics["by_feature"]:
        assert f["face"] == "roller" and 20.0 <= f["mean_force_n"] <= 30.0 and f["peak_force_n"] <= 60.0
    assert metrics["min_body_clearance_m"] >= 0.0
    assert len(metrics["other_tool"]) == 7 and len(metrics["summary"]) == 9
    assert (run / "step0_drape.png").stat().st_size > 10_000
    # planning, execution and judging progress are in the event log
    log = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
    planning = [e for e in log if e["event"] == "planning_progress"]
    assert planning and planning[-1]["features"] == 2 and planning[-1]["features_done"] >= 1
    assert max(e["strokes_total"] for e in planning) == len(metrics["strokes"])
    judging = [e for e in log if e["event"] == "judging_progress"]
    assert judging[-1]["done"] == judging[-1]["total"] == len(metrics["strokes"])


def _example(tmp_path, name: str):
    from helpers import MOULDS, ROOT

    text = (ROOT / "examples" / "recipes" / name).read_text().replace("../moulds/", f"{MOULDS}/")
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.slow
def test_with_the_suction_grid_mounted_the_grids_area_is_draped_by_the_grid_planner(tmp_path):
    """The edge panel's one area goes to the grid: auto_drape's plan is the grid skill's (arm and
    grid phases), previewed and validated like any other."""
    from drapecell.core.dry_run import dry_run

    path = _example(tmp_path, "edge_panel_auto_drape.yaml")
    (preview,) = dry_run(path, tmp_path / "plan")
    assert preview.ok and preview.skill == "auto_drape" and preview.summary.startswith("area-0 with suction_grid: square wave")
    assert preview.trajectories == 3
    # the grid's strokes are checked as the grid driver will check them, and so is their sequence
    assert preview.device_motions == "3 grid"
    checks = json.loads((tmp_path / "plan" / "step0_auto_drape" / "devices.json").read_text())
    assert [c["ok"] for c in checks] == [True] * 3 and all(c["samples"] > 1 for c in checks)


def test_a_mould_with_nothing_for_the_robot_gets_an_empty_plan_naming_the_person(tmp_path):
    from helpers import context

    skills, recipe, ctx = context(tmp_path, "propeller_blade", "combined", pose="{position: [-0.3, 0.0, -0.3], rpy_deg: [0, 0, 180]}")
    plan = skills["auto_drape"].plan(ctx, recipe.step_params[0])
    assert plan.trajectories == [] and plan.metrics["order"] == []
    assert plan.summary.startswith("nothing draped by the robot")  # never a plain "succeeded"
    (person,) = plan.metrics["human"]
    assert person["feature"] == "area-0" and "no tool suits" in person["reason"]


@pytest.mark.slow
def test_combined_tool_drapes_a_short_omega_stringer_with_all_three_faces_end_to_end(tmp_path):
    """The middle 0.12 m of the omega stringer, every feature by the combined tool (stamp roll-offs
    on the flanges, squeegee over the walls, top and outside edges, roller in the fillets), run on
    the sim arm: succeeded, every feature covered 100 % by the executed motion, forces within the
    caps, the tool body clear of the mould, three faces used without a tool change."""
    from drapecell.core.geometry.mesh import Mesh, load_mesh, save_mesh
    from helpers import MOULDS, ROOT

    full = load_mesh(MOULDS / "omega_stringer.ply")
    x = full.vertices[full.faces][:, :, 0]
    keep = ((x >= 0.24 - 1e-9) & (x <= 0.36 + 1e-9)).all(axis=1)  # the middle 0.12 m
    used, faces = np.unique(full.faces[keep], return_inverse=True)
    save_mesh(Mesh(full.vertices[used], faces.reshape(-1, 3), "omega_short"), tmp_path / "omega_short.ply")
    text = (ROOT / "examples" / "recipes" / "omega_stringer_combined.yaml").read_text()
    text = text.replace("../moulds/omega_stringer.ply", str(tmp_path / "omega_short.ply"))
    recipe = tmp_path / "omega_short.yaml"
    recipe.write_text(text)
    _, metrics = run_recipe(recipe, tmp_path, timeout_s=600)
    faces_used = {f["face"] for f in metrics["by_feature"]}
    assert faces_used == {"combined.squeegee", "combined.roller", "combined.stamp"}
    assert metrics["human"] == [] and metrics["other_tool"] == []
    assert all(c == 1.0 for c in metrics["coverage"].values()), metrics["coverage"]
    assert len(metrics["coverage"]) == 9
    from drapecell.core.contact.force import force_cap

    caps = {face.name: force_cap(face) for face in combined().faces}
    for f in metrics["by_feature"]:
        assert 0.0 < f["peak_force_n"] <= caps[f["face"]], f
    assert metrics["min_body_clearance_m"] >= 0.0


def run_recipe(recipe, tmp_path, timeout_s: float):
    """``drapecell run`` of ``recipe`` as a user runs it: (run record folder, the auto_drape step's
    metrics), after checking it succeeded."""
    import json
    import subprocess
    import sys

    runs = tmp_path / "runs"
    done = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(recipe), "--runs-dir", str(runs)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (run,) = runs.iterdir()
    assert json.loads((run / "summary.json").read_text())["status"] == "succeeded"
    metrics = next(
        m for m in (json.loads(line).get("metrics") for line in (run / "events.jsonl").read_text().splitlines()) if m and "by_feature" in m
    )
    return run, metrics


def test_the_planned_touch_kept_with_each_stroke_is_the_contact_models_along_its_path(omega_roller_plan):
    """Coverage reuses the mould points each stroke's contact check found when it was planned:
    they are what the contact model gives along the stroke's path, computed afresh."""
    import dataclasses

    from drapecell.core.contact.force import face_contact
    from drapecell.core.contact.strokes import planned_touch
    from drapecell.core.motion.surface_path import CONTACT

    _, plan = omega_roller_plan
    assert plan.strokes and all(s.touched is not None for s in plan.strokes)
    for s in plan.strokes:
        fresh = face_contact(s.face.geometry, s.face_poses[s.path.kind == CONTACT], plan.workspace.mould, s.face.stiffness)
        assert np.array_equal(s.touched.points, fresh.touched_points())
    bare = [dataclasses.replace(s, touched=None) for s in plan.strokes]  # as loaded from a plan file
    assert np.array_equal(planned_touch(plan.workspace, bare), planned_touch(plan.workspace, plan.strokes))
    assert all(s.touched is not None for s in bare)  # computed once, then kept


def _reported_states(plan, every: int = 40, noise_rad: float = 2e-4, seed: int = 3):
    """A state stream for each stroke: its planned joints every ``every`` samples, with seeded
    joint noise (what an arm's encoders and tracking add)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    out = {}
    for s in plan.strokes:
        q = np.vstack([s.trajectory.q[::every], s.trajectory.q[-1:]])
        out[s.trajectory.id] = [SimpleNamespace(q=row) for row in q + rng.normal(0.0, noise_rad, q.shape)]
    return out


def test_the_executed_judgement_does_not_depend_on_the_order_strokes_are_judged_in(omega_roller_plan):
    """Strokes judged in any order (as the arm finishes them, the rest after the motion) give the
    same rows, forces and coverage as judging them all in order, and a feature's coverage is what
    the union of every stroke's pressed points covers (the same for which face pressed first)."""
    from drapecell.core.contact.coverage import coverage, first_pressed_by
    from drapecell.core.contact.judgement import ExecutedJudgement, evaluate_executed

    _, plan = omega_roller_plan
    states = _reported_states(plan)
    ordered_cov: dict = {}
    ordered = evaluate_executed(plan, lambda tid: states.get(tid, []), ordered_cov)

    pressed: dict[str, list[np.ndarray]] = {}

    class Recording(ExecutedJudgement):
        def _press(self, points, face):
            pressed.setdefault(face, []).append(points)
            super()._press(points, face)

    shuffled = Recording(plan, lambda tid: states.get(tid, []))
    for k in np.random.default_rng(7).permutation(len(plan.strokes)):
        shuffled.judge(int(k))
    shuffled_cov: dict = {}
    assert json.dumps(shuffled.result(shuffled_cov), sort_keys=True) == json.dumps(ordered, sort_keys=True)
    everywhere = np.vstack([p for pts in pressed.values() for p in pts])
    assert len(everywhere) and set(ordered_cov) == set(plan.targets)
    for fid, samples in plan.targets.items():
        union = coverage(samples, everywhere)
        assert np.array_equal(ordered_cov[fid].covered, union.covered) and ordered_cov[fid].fraction == union.fraction
        assert np.array_equal(shuffled_cov[fid].covered, union.covered)
        names, by = first_pressed_by(samples, {face: np.vstack(pts) for face, pts in pressed.items()})
        assert ordered_cov[fid].faces == names and np.array_equal(ordered_cov[fid].pressed_by, by)
    assert any(c > 0.5 for c in ordered["coverage"].values()), ordered["coverage"]


def test_execute_contact_judges_each_stroke_while_the_arm_runs_the_next(omega_roller_plan, monkeypatch):
    """The arm (a stand-in that reports the states above) is still running the last trajectory
    when every stroke before it has been judged: the judgement runs beside the motion, so only
    the last stroke is left to judge when the motion ends. A stroke the judgement fails on is
    raised from execute_contact, not lost on its thread."""
    import threading
    from types import SimpleNamespace

    from drapecell.core.contact import judgement as judging
    from drapecell.core.device_follow import Outcome
    from drapecell.core.skill import Status

    _, plan = omega_roller_plan
    states = _reported_states(plan)
    stroke_of = {s.trajectory.id: k for k, s in enumerate(plan.strokes)}
    earlier = {stroke_of[t.id] for t in plan.trajectories[:-1] if t.id in stroke_of}
    changed = threading.Condition()
    rows: dict = {}
    seen_before_last: list[set[int]] = []
    original_judge = judging.ExecutedJudgement.judge

    def judge(self, k):
        original_judge(self, k)
        with changed:
            rows.update(self.rows)
            changed.notify_all()

    class Arm:
        wait_for_judgement = True

        def states_of(self, tid):
            return states.get(tid, [])

        def execute(self, traj, control, listener):
            if traj is plan.trajectories[-1] and self.wait_for_judgement:
                with changed:  # bounded wait for the judging thread (no sleep)
                    changed.wait_for(lambda: earlier <= set(rows), timeout=120.0)
                    seen_before_last.append(earlier & set(rows))
            return Outcome(Status.SUCCEEDED, total=len(traj.q))

    monkeypatch.setattr(judging.ExecutedJudgement, "judge", judge)
    control = SimpleNamespace(abort_reason=None, status_listener=None)
    result = judging.execute_contact(plan, SimpleNamespace(cobot=lambda device: Arm()), control)
    assert earlier and seen_before_last == [earlier]
    assert result.status is Status.SUCCEEDED and len(result.metrics["strokes"]) == len(plan.strokes)
    assert all("peak_force_n" in row for row in result.metrics["strokes"])

    def failing(self, k):
        raise RuntimeError(f"judging stroke {k} failed")

    monkeypatch.setattr(judging.ExecutedJudgement, "judge", failing)
    quick = Arm()
    quick.wait_for_judgement = False
    with pytest.raises(RuntimeError, match="judging stroke 0 failed"):
        judging.execute_contact(plan, SimpleNamespace(cobot=lambda device: quick), control)


def test_a_feature_the_plan_leaves_short_is_said_to_be_with_what_is_left_and_beside_what(omega_roller_plan, monkeypatch):
    import dataclasses

    from helpers import host

    ctx, _ = omega_roller_plan
    real = ctx.feature_planners["roller"]
    assert real.plan is not None

    def half_the_passes(*args, **kwargs):  # a planner that leaves part of its feature
        strokes = real.plan(*args, **kwargs)
        return strokes[: len(strokes) // 2]

    monkeypatch.setitem(ctx.feature_planners, "roller", dataclasses.replace(real, plan=half_the_passes))
    skill = host().skills()["auto_drape"]
    plan = skill.plan(ctx, skill.Params(features=["edge-3"]))
    share = plan.metrics["planned_coverage"]["edge-3"]
    assert share < 1.0
    (entry,) = plan.metrics["order"]
    said = entry["short_of_full"]
    assert said["planned"] == share and 0 < said["samples_left"] < said["samples"]
    assert said["beside"] and all(b["holder"] == "not in this step" for b in said["beside"].values())  # the rest were left out
    assert "edge-3 planned to " in plan.summary and "100 %" not in plan.summary.split("edge-3 planned to ")[1]
