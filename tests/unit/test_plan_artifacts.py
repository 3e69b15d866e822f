"""Plans as artifacts: content hashes naming what changed, the plan file's round trip (shared
objects named, not copied), the cache, the re-check against the arm, planning progress, and a
planning child process that leaves nothing behind when it is ended."""

from __future__ import annotations

import dataclasses
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from drapecell.core import plan_cache, plan_hash
from drapecell.core.errors import DrapecellError
from drapecell.core.plan_file import (
    PlanMismatch,
    check_inputs,
    dumps_plans,
    load_plan,
    loads_plans,
    read_manifest,
    save_plan,
    start_mismatch,
)
from drapecell.core.planning import PlanScene, initial_joints, plan_steps
from drapecell.core.plugins import load_plugins
from drapecell.core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[2]
MOVE = ROOT / "examples" / "recipes" / "demo_move.yaml"


@pytest.fixture(scope="module")
def host():
    return load_plugins()


def _recipe(tmp_path: Path, host, text: str | None = None, mould_bytes: bytes | None = None):
    """demo_move with the tray as its mould (a copy in tmp_path, so a test may change its bytes)."""
    mould = tmp_path / "tray.ply"
    if not mould.exists():
        shutil.copyfile(ROOT / "examples" / "moulds" / "tray.ply", mould)
    if mould_bytes is not None:
        mould.write_bytes(mould_bytes)
    base = MOVE.read_text().replace(
        "steps:", f"mould:\n  mesh: {mould}\n  pose: {{position: [-0.75, 0, 0], rpy_deg: [0, 0, 0]}}\nsteps:", 1
    )
    path = tmp_path / "recipe.yaml"
    path.write_text(text if text is not None else base)
    return load_recipe(path, host=host), base


def test_each_changed_part_is_named(tmp_path, host, monkeypatch):
    recipe, base = _recipe(tmp_path, host)
    before = plan_hash.plan_inputs(recipe, host)
    assert set(before) >= {"recipe", "mould", "robot", "drapecell", "tool combined", "tool roller"}
    assert plan_hash.plan_inputs(recipe, host) == before  # deterministic

    edited, _ = _recipe(tmp_path, host, base.replace("speed_fraction: 0.6}", "speed_fraction: 0.5}", 1))
    assert plan_hash.what_changed(before, plan_hash.plan_inputs(edited, host)) == ["recipe"]

    recipe, _ = _recipe(tmp_path, host, base, mould_bytes=(tmp_path / "tray.ply").read_bytes() + b"\n")
    assert plan_hash.what_changed(before, plan_hash.plan_inputs(recipe, host)) == ["mould"]
    recipe, _ = _recipe(tmp_path, host, base, mould_bytes=(ROOT / "examples" / "moulds" / "tray.ply").read_bytes())

    urdf = tmp_path / "robot.urdf"
    urdf.write_bytes(plan_hash.robot_urdf("ur10").read_bytes() + b"<!-- recalibrated -->")
    with monkeypatch.context() as m:
        m.setattr(plan_hash, "robot_urdf", lambda name: urdf)
        assert plan_hash.what_changed(before, plan_hash.plan_inputs(recipe, host)) == ["robot"]

    tools = host.offered("tool")
    changed = {**tools, "roller": dataclasses.replace(tools["roller"], radius_m=tools["roller"].radius_m * 1.01)}
    with monkeypatch.context() as m:
        m.setattr(type(host), "offered", lambda self, kind: changed if kind == "tool" else tools)
        assert plan_hash.what_changed(before, plan_hash.plan_inputs(recipe, host)) == ["tool roller"]

    with monkeypatch.context() as m:
        m.setattr(plan_hash, "drapecell_version", lambda: "99.0")
        assert plan_hash.what_changed(before, plan_hash.plan_inputs(recipe, host)) == ["drapecell"]

    assert plan_hash.plan_inputs(recipe, host) == before


@pytest.fixture(scope="module")
def planned(tmp_path_factory, host):
    """demo_move planned once (three move steps, a few seconds), with its scene and inputs."""
    tmp = tmp_path_factory.mktemp("planned")
    recipe, _ = _recipe(tmp, host)
    scene = PlanScene.of(recipe, host)
    q = {"arm": initial_joints(recipe)}
    plans = plan_steps(recipe, q, host, scene=scene)
    return recipe, scene, plan_hash.plan_inputs(recipe, host), q, plans, tmp


def test_a_plan_file_loads_exactly_the_plan_and_refuses_other_inputs(planned, tmp_path):
    recipe, scene, inputs, q, plans, _ = planned
    path = tmp_path / "plan.drapecell"
    manifest = save_plan(path, plans, scene, inputs, q)
    assert manifest.key == plan_hash.plan_key(inputs) and [s["trajectories"] for s in manifest.steps] == [1, 1, 1]
    _, loaded = load_plan(path, PlanScene.of(recipe, scene.host), inputs)
    assert [p.skill for p in loaded] == [p.skill for p in plans]
    for a, b in zip(plans, loaded):
        for x, y in zip(a.trajectories, b.trajectories):
            assert x.id == y.id and np.array_equal(x.q, y.q) and np.array_equal(x.ddq, y.ddq) and x.dt == y.dt
    other = {**inputs, "mould": "0" * 64}
    with pytest.raises(PlanMismatch, match=r"another mould than the present one"):
        load_plan(path, scene, other)
    with pytest.raises(PlanMismatch, match=r"another recipe, tool roller than"):
        check_inputs(path, read_manifest(path), {**inputs, "recipe": "1" * 64, "tool roller": "2" * 64})
    assert start_mismatch(manifest, q, 1e-4) == ""
    moved = {"arm": q["arm"] + np.array([0, 0, 0.01, 0, 0, 0])}
    assert "joint 2" in start_mismatch(manifest, moved, 1e-4)


def test_a_damaged_or_foreign_plan_file_is_one_clear_error(planned, tmp_path):
    recipe, scene, inputs, q, plans, _ = planned
    path = tmp_path / "plan.drapecell"
    save_plan(path, plans, scene, inputs, q)
    with zipfile.ZipFile(path) as z:
        manifest = z.read("manifest.json")
    with zipfile.ZipFile(tmp_path / "bad.drapecell", "w") as z:
        z.writestr("manifest.json", manifest)
        z.writestr("plans.pickle", b"not the plans")
    with pytest.raises(DrapecellError, match="damaged"):
        load_plan(tmp_path / "bad.drapecell", scene, inputs)
    (tmp_path / "text.drapecell").write_text("hello")
    with pytest.raises(DrapecellError, match="not a drapecell plan file"):
        read_manifest(tmp_path / "text.drapecell")
    with pytest.raises(DrapecellError, match="no plan file"):
        read_manifest(tmp_path / "nowhere")


def test_shared_objects_are_named_and_rebuilt_once(planned):
    """Robot models, IK solvers and the mould's distance scene are rebuilt from the scene, one per
    TCP and one per plan, not copied; tools are the plugin's own objects."""
    from drapecell.core.contact.collision import MouldDistance
    from drapecell.core.motion.ik import IkSolver
    from drapecell.core.robot import RobotModel

    recipe, scene, *_ = planned
    T = np.eye(4)
    T[2, 3] = 0.15
    robot = RobotModel(scene.robot.name, scene.robot.urdf, T_flange_tcp=T)
    distance = MouldDistance(scene.mould.mesh)
    graph = {
        "a": distance,
        "b": [distance],
        "robot": robot,
        "ik": IkSolver(robot),
        "tool": scene.tools["roller"],
        "ctx_mould": scene.mould,
        "bare": scene.robot,
    }
    data = dumps_plans(graph, scene)
    assert len(data) < 20_000  # names, not a pickled mesh or URDF
    other = PlanScene.of(recipe, scene.host)
    back = loads_plans(data, other)
    assert back["a"] is back["b"][0] and isinstance(back["a"], MouldDistance) and back["a"] is not distance
    assert back["ik"].robot is back["robot"] and np.array_equal(back["robot"].T_flange_tcp, T)
    assert back["tool"] is other.tools["roller"] and back["ctx_mould"] is other.mould and back["bare"] is other.robot
    d0 = distance.query(np.array([[-0.75, 0.0, 0.3]]))[0]
    assert np.allclose(back["a"].query(np.array([[-0.75, 0.0, 0.3]]))[0], d0)


def test_a_plan_file_leaves_out_the_strokes_planned_touch_and_a_workers_result_carries_it(planned):
    """The mould points a stroke's planned contact touched (kept for the plan's coverage) are
    hundreds of kB a stroke: a plan file leaves them out (a loaded stroke computes them again);
    a planning worker's result brings them to the planner."""
    from drapecell.core import plan_parallel
    from drapecell.core.contact.force import PlannedTouch

    _, scene, *_ = planned
    points = np.random.default_rng(0).normal(size=(5000, 3))
    graph = {"touched": PlannedTouch(points), "kept": points[:3]}
    from_file = loads_plans(dumps_plans(graph, scene), scene)
    assert from_file["touched"] is None and np.array_equal(from_file["kept"], points[:3])
    assert len(dumps_plans(graph, scene)) < 20_000
    from_worker = plan_parallel.loads(plan_parallel.dumps(graph, scene), scene)
    assert np.array_equal(from_worker["touched"].points, points)


def test_the_cache_keeps_the_newest_entries(tmp_path, monkeypatch):
    monkeypatch.setenv("DRAPECELL_PLAN_CACHE", str(tmp_path / "cache"))
    monkeypatch.setattr(plan_cache, "MAX_ENTRIES", 2)
    source = tmp_path / "p.drapecell"
    source.write_bytes(b"x")
    for i, key in enumerate(["a", "b", "c"]):
        plan_cache.store(key, source)
        import os

        os.utime(plan_cache.entry(key), (1000 + i, 1000 + i))
    plan_cache.store("c", source)
    assert plan_cache.lookup("a") is None and plan_cache.lookup("b") is not None and plan_cache.lookup("c") is not None
    assert not list((tmp_path / "cache").glob(".*tmp"))


def test_recheck_names_a_trajectory_beyond_the_arms_limits(planned):
    from drapecell.core.plan_checks import recheck_for_arm

    recipe, scene, inputs, q, plans, _ = planned
    names = {"arm": scene.robot.joint_names}
    assert recheck_for_arm(plans, scene.robot, scene.tools, names) == ""
    fast = [dataclasses.replace(p, trajectories=list(p.trajectories)) for p in plans]
    t = fast[1].trajectories[0]
    fast[1].trajectories[0] = dataclasses.replace(t, dq=t.dq * 3.0)
    problem = recheck_for_arm(fast, scene.robot, scene.tools, names)
    assert problem.startswith("step 1 (move) trajectory 0:") and "velocity" in problem
    assert "has ['a', 'b'" in recheck_for_arm(plans, scene.robot, scene.tools, {"arm": ("a", "b", "c", "d", "e", "f")})


def test_a_plan_files_verdicts_spare_only_the_tcp_checks_of_a_run(planned, tmp_path):
    """A run of a plan file repeats every joint check against the arm; the TCP checks, fixed by the
    file's hashed plan and robot model, come from the verdict the file was written with."""
    from drapecell.core.plan_checks import plan_verdicts, recheck_for_arm
    from drapecell.core.plan_file import step_verdicts

    recipe, scene, inputs, q, plans, _ = planned
    names = {"arm": scene.robot.joint_names}
    verdicts = plan_verdicts(plans, scene.robot, scene.tools)
    assert verdicts == ["", "", ""]
    path = tmp_path / "plan.drapecell"
    assert step_verdicts(save_plan(path, plans, scene, inputs, q, verdicts)) == verdicts
    assert step_verdicts(read_manifest(path)) == verdicts
    assert step_verdicts(save_plan(tmp_path / "old.drapecell", plans, scene, inputs, q)) == [None, None, None]

    slow = [dataclasses.replace(p, validation=[dict(v) for v in p.validation]) for p in plans]
    slow[2].validation[0]["tcp_speed_limit"] = 1e-6  # m/s: every move breaks it, no joint check does
    full = recheck_for_arm(slow, scene.robot, scene.tools, names)
    assert full.startswith("step 2 (move) trajectory 0: TCP speed")
    assert recheck_for_arm(slow, scene.robot, scene.tools, names, [None, None, None]) == full
    assert plan_verdicts(slow, scene.robot, scene.tools)[2].startswith("trajectory 0: TCP speed")
    assert recheck_for_arm(slow, scene.robot, scene.tools, names, ["", "", ""]) == ""
    assert recheck_for_arm(plans, scene.robot, scene.tools, names, ["", "", "trajectory 0: kept"]) == "step 2 (move) trajectory 0: kept"

    fast = [dataclasses.replace(p, trajectories=list(p.trajectories)) for p in plans]
    t = fast[1].trajectories[0]
    fast[1].trajectories[0] = dataclasses.replace(t, dq=t.dq * 3.0)
    problem = recheck_for_arm(fast, scene.robot, scene.tools, names, ["", "", ""])
    assert problem.startswith("step 1 (move) trajectory 0:") and "velocity" in problem


def test_dry_run_reports_progress_writes_one_picture_per_step_and_reuses_its_cache(planned, tmp_path):
    from drapecell.core.dry_run import dry_run

    recipe, *_ = planned
    seen: list[tuple[str, dict]] = []
    previews = dry_run(recipe.path, tmp_path / "plan", on_progress=lambda phase, d: seen.append((phase, d)))
    assert [p.ok for p in previews] == [True] * 3
    planning = [d for phase, d in seen if phase == "planning"]
    assert [d["step"] for d in planning if d["features_done"] == d["features"]] == [0, 1, 2]
    assert all(d["steps"] == 3 and d["elapsed_s"] >= 0 for d in planning)
    files = sorted(str(p.relative_to(tmp_path / "plan")) for p in (tmp_path / "plan").rglob("*") if p.is_file())
    assert files == ["plan.drapecell", "plan.json", "plan_source.txt"] + [
        f"step{i}_move/{name}" for i in range(3) for name in ("summary.png", "trajectories.npz", "validation.json")
    ]
    first = read_manifest(tmp_path / "plan")
    seen.clear()
    dry_run(recipe.path, tmp_path / "plan", on_progress=lambda phase, d: seen.append((phase, d)))
    assert not [d for phase, d in seen if phase == "planning"]  # from the cache: nothing planned
    assert (tmp_path / "plan" / "plan_source.txt").read_text().startswith("plan cache: ")
    again = read_manifest(tmp_path / "plan")
    assert again.plans_sha256 == first.plans_sha256 and again.key == first.key
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".plan")]


def test_an_ended_planning_child_leaves_nothing(tmp_path, monkeypatch):
    """The planner is a child process: an exception in its parent while it plans (Ctrl-C) ends it
    at once; no plan file and no temporary folder remain."""
    import tempfile

    from drapecell.core.plan_process import plan_in_child

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))

    def on_progress(data):
        raise KeyboardInterrupt  # the first report comes as step 0 begins planning

    with pytest.raises(KeyboardInterrupt):
        plan_in_child(MOVE, {"arm": np.radians([0, -90, 90, -90, -90, 0])}, on_progress)
    assert not list(tmp_path.iterdir())
    planners = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            text = cmdline.read_bytes().decode(errors="replace")
        except OSError:
            continue
        if "drapecell.core.plan_process" in text and str(tmp_path) in text:
            planners.append(cmdline.parent.name)
    assert planners == []


def test_a_planning_error_in_the_child_is_the_planners_message(tmp_path):
    from drapecell.core.errors import PlanningError
    from drapecell.core.plan_process import plan_in_child

    text = MOVE.read_text().replace("through: [home]", "through: [nowhere]")
    path = tmp_path / "recipe.yaml"
    path.write_text(text)
    # a recipe error (an unknown pose) is the recipe's, not the planner's
    with pytest.raises(DrapecellError) as caught:
        plan_in_child(path, {"arm": np.radians([0, -90, 90, -90, -90, 0])}, lambda d: None)
    assert "nowhere" in str(caught.value) and not isinstance(caught.value, PlanningError)


def test_coverage_from_the_quickly_built_tree_is_the_exhaustive_one():
    """The touched points' k-d tree is built by sliding midpoints (faster); which samples are
    covered is the same as checking every sample against every touched point."""
    from drapecell.core.contact.coverage import COVERAGE_RADIUS_M, FeatureSamples, coverage

    rng = np.random.default_rng(7)
    samples = FeatureSamples("f", rng.uniform(0.0, 0.05, (400, 3)) * [1, 1, 0.02], np.ones(400))
    touched = np.repeat(rng.uniform(0.0, 0.05, (300, 3)) * [1, 1, 0.02], 5, axis=0) + rng.normal(0, 1e-4, (1500, 3))
    d = np.linalg.norm(samples.points[:, None] - touched[None], axis=2).min(axis=1)
    got = coverage(samples, touched)
    assert np.array_equal(got.covered, d <= COVERAGE_RADIUS_M) and 0 < got.covered.sum() < 400
