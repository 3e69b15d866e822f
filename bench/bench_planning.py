"""Planning benchmark: how long `drapecell plan` takes, what the plan folder costs, and how soon
`drapecell run` moves when the recipe's plan is cached.

Run: .venv/bin/python bench/bench_planning.py [--recipes dome_auto_drape.yaml tray_auto_drape.yaml]

For each recipe (planned once, in this process, as `drapecell plan` plans it):

- planning [s]: every step planned (core/planning.py);
- the plan folder as it was written before (three PNGs per trajectory: joints, TCP speed, TCP
  path over the mould; the baseline, measured here on the same plan) and as it is written now
  (one summary picture per step, one trajectories.npz, the validation reports, the plan file);
- a cached `plan`: the whole `dry_run` again with the plan in the cache;
- the ratio of `plan` before (planning + the old folder) to `plan` now, first and cached.

Then, for the first recipe, `drapecell run` as a person starts it, with that plan in the cache:
the time from starting the command to its "moving" line (the driver reports the first planned
trajectory running; the sim cell's start-up included), after which the run is ended with SIGTERM
(the arm stops on its path). Figures depend on machine load.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def plan_once(recipe_path: Path, cache: Path) -> dict:
    from drapecell.core import progress
    from drapecell.core.dry_run import _write_folder, dry_run
    from drapecell.core.motion.plots import write_motion_plots
    from drapecell.core.plan_checks import RobotsByTcp
    from drapecell.core.plan_file import save_plan
    from drapecell.core.plan_hash import plan_inputs, plan_key
    from drapecell.core import plan_cache
    from drapecell.core.planning import PlanScene, initial_joints, plan_steps
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for

    host = plugin_host_for(recipe_path)
    recipe = load_recipe(recipe_path, host.skills())
    arms = {d.name for d in recipe.model.cell.drivers if d.kind == "cobot"}
    q = {a: initial_joints(recipe) for a in arms}
    scene = PlanScene.of(recipe, host)
    t0 = time.perf_counter()
    last = {"t": 0.0}

    def show(p) -> None:
        if time.perf_counter() - last["t"] > 10:
            last["t"] = time.perf_counter()
            print(f"  … {p.elapsed_s:.0f} s: step {p.step}, features {p.features_done}/{p.features}, {p.strokes_total} strokes",
                  flush=True)

    with progress.tracking(show, len(recipe.model.steps)):
        plans = plan_steps(recipe, q, host, scene=scene)
    planning_s = time.perf_counter() - t0
    trajectories = sum(len(p.trajectories) for p in plans)

    work = Path(tempfile.mkdtemp(prefix="bench-plan-"))
    try:
        # the baseline: the folder as written before, three pictures and one npz per trajectory
        t0 = time.perf_counter()
        robots = RobotsByTcp(scene.robot)
        mould = scene.mould
        for i, plan in enumerate(plans):
            step_dir = work / "old" / f"step{i}_{plan.skill}"
            step_dir.mkdir(parents=True)
            for k, traj in enumerate(plan.trajectories):
                extra = plan.validation[k] if k < len(plan.validation) else {}
                np.savez_compressed(step_dir / f"trajectory{k}.npz", q=traj.q, dq=traj.dq, ddq=traj.ddq, dt=traj.dt,
                                    joint_names=np.array(traj.joint_names))
                write_motion_plots(step_dir, traj, robot=robots.at(plan.tcp_of(k, scene.tools)),
                                   tcp_speed_limit=extra.get("tcp_speed_limit"), reference_path=extra.get("reference_path"),
                                   mould_vertices=mould.mesh.vertices if mould is not None else None,
                                   mould_triangles=mould.mesh.faces if mould is not None else None, prefix=f"trajectory{k}_")
        old_pictures_s = time.perf_counter() - t0
        # the validation the old folder had as well, timed on its own so the old folder's cost is complete
        from drapecell.core.plan_checks import check_plan

        t0 = time.perf_counter()
        for plan in plans:
            check_plan(plan, robots, scene.tools)
        validation_s = time.perf_counter() - t0
        old_files = sum(1 for p in (work / "old").rglob("*") if p.is_file())

        t0 = time.perf_counter()
        (work / "new").mkdir()
        _write_folder(work / "new", plans, scene, lambda *a: None)
        inputs = plan_inputs(recipe, host)
        save_plan(work / "new" / "plan.drapecell", plans, scene, inputs, q)
        new_folder_s = time.perf_counter() - t0
        new_files = sum(1 for p in (work / "new").rglob("*") if p.is_file())
        plan_size = (work / "new" / "plan.drapecell").stat().st_size

        os.environ["DRAPECELL_PLAN_CACHE"] = str(cache)
        plan_cache.store(plan_key(inputs), work / "new" / "plan.drapecell")
        t0 = time.perf_counter()
        dry_run(recipe_path, work / "cached")
        cached_s = time.perf_counter() - t0
        assert (work / "cached" / "plan_source.txt").read_text().startswith("plan cache")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    before = planning_s + old_pictures_s + validation_s
    now = planning_s + new_folder_s
    return {"recipe": recipe_path.name, "steps": len(plans), "trajectories": trajectories, "planning_s": planning_s,
            "old_folder_s": old_pictures_s + validation_s, "old_files": old_files, "new_folder_s": new_folder_s,
            "new_files": new_files, "plan_file_mb": plan_size / 1e6, "plan_before_s": before, "plan_now_s": now,
            "plan_cached_s": cached_s, "ratio_first": before / now, "ratio_cached": before / cached_s}


def first_motion(recipe_path: Path, cache: Path, timeout_s: float = 300.0) -> float:
    """Seconds from starting `drapecell run` (plan cached) to the runtime's "moving" line (the
    driver reports the first trajectory running)."""
    import threading

    runs = Path(tempfile.mkdtemp(prefix="bench-runs-"))
    env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(cache), "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    process = subprocess.Popen([sys.executable, "-m", "drapecell.core.cli", "run", str(recipe_path), "--runs-dir", str(runs)],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    timer = threading.Timer(timeout_s, process.kill)
    timer.start()
    source = ""
    try:
        assert process.stdout is not None
        for line in process.stdout:
            if line.startswith("plan: "):
                source = line.strip()
            if line.rstrip().endswith("): moving"):
                moved = time.monotonic() - t0
                if not source.startswith("plan: plan cache"):
                    raise SystemExit(f"the run did not take its plan from the cache: {source!r}")
                return moved
        raise SystemExit(f"drapecell run ended (exit {process.wait()}) before moving")
    finally:
        timer.cancel()
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        shutil.rmtree(runs, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["dome_auto_drape.yaml", "tray_auto_drape.yaml"])
    args = parser.parse_args()
    cache = Path(tempfile.mkdtemp(prefix="bench-plan-cache-"))
    try:
        rows = []
        for name in args.recipes:
            path = ROOT / "examples" / "recipes" / name
            print(f"planning {name} …", flush=True)
            row = plan_once(path, cache)
            rows.append(row)
            print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}), flush=True)
        moved = first_motion(ROOT / "examples" / "recipes" / args.recipes[0], cache)
        print()
        print(f"{'recipe':<26} {'trajs':>5} {'planning':>9} {'old folder':>10} {'files':>5} {'new folder':>10} {'files':>5} "
              f"{'plan before':>11} {'plan now':>9} {'ratio':>6} {'cached':>7} {'ratio':>6}")
        for r in rows:
            print(f"{r['recipe']:<26} {r['trajectories']:>5} {r['planning_s']:>8.1f}s {r['old_folder_s']:>9.1f}s {r['old_files']:>5} "
                  f"{r['new_folder_s']:>9.1f}s {r['new_files']:>5} {r['plan_before_s']:>10.1f}s {r['plan_now_s']:>8.1f}s "
                  f"{r['ratio_first']:>5.2f}× {r['plan_cached_s']:>6.1f}s {r['ratio_cached']:>5.1f}×")
        print(f"\n`drapecell run {args.recipes[0]}` with its plan cached: first motion {moved:.1f} s after the command started "
              f"(without the cache: start-up + planning, {rows[0]['planning_s']:.0f} s of planning above)")
    finally:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
