"""Planning benchmark: `drapecell plan` serial (the baseline revision, today's code path) against
this tree's on one worker and fanned out on every core, a cached `plan`, and how soon `drapecell
run` moves when the recipe's plan is cached.

Run: .venv/bin/python bench/bench_planning.py [--recipes dome_auto_drape.yaml tray_auto_drape.yaml]
                                              [--baseline-rev REV] [--workers N]

For each recipe, in this one run and on this machine's present load:

- baseline: `drapecell plan RECIPE` of the baseline revision (``--baseline-rev``, by default the
  revision before parallel planning: one process, every feature from where the last ended),
  extracted from this repository with `git archive` and run from there;
- serial: `drapecell plan RECIPE --workers 1` of this tree (features planned apart, joined in
  order, all in one process); parallel: the same with ``--workers N`` (default: every core);
  both with the plan cache off; then `plan` again with the cache (the plan from the cache);
- asserted: the parallel plan has the serial plan's strokes (labels, trajectories) and planned
  coverage; the baseline's strokes and coverage are printed beside them;
- the ratios baseline / parallel and serial / parallel, and the targets (dome ≤ 30 s, tray ≤ 60 s).

``--verdict RECIPE``: only RECIPE planned (into the bench's own plan cache) and run to its end:
how long after each contact step's motion its executed-motion verdict came (the step's
``judged_after_motion_s``; target 5 s).

``--stamp-tiles N``: only the first N tiles of the first recipe's stamp area (its plate), planned
in this process through the stamp's pieces on one worker and on ``--workers``: the times, their
ratio and whether the strokes are the same (a figure that fits a loaded machine where whole plans
take many minutes).

Then, for the first recipe, `drapecell run` as a person starts it, with its plan cached: the time
from starting the command to its "moving" line (the driver reports the first planned trajectory
running; the sim cell's start-up included), after which the run is ended with SIGTERM (the arm
stops on its path). Each `plan` runs as its own process, as a person runs it; wall-clock times.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "434f1d0"  # the planner before parallel planning (one process, features chained)
TARGETS_S = {"dome_auto_drape.yaml": 30.0, "tray_auto_drape.yaml": 60.0}
VERDICT_TARGET_S = 5.0  # the executed-motion verdict this soon after the motion ends


def baseline_tree(rev: str, into: Path) -> Path:
    """The baseline revision's packages as an importable ``drapecell`` under ``into`` (PYTHONPATH)."""
    package = into / "drapecell"
    package.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev, "core", "skills", "plugins", "drivers"], capture_output=True, check=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(package)], input=archive, check=True)
    (package / "__init__.py").write_text("")
    return into


def timed_plan(recipe: Path, out: Path, env: dict, timeout_s: float, extra: tuple[str, ...] = ()) -> tuple[float, str]:
    """(wall-clock seconds, what it did: files written, CPU seconds of the `plan` process and its
    workers, the load average when it ended)."""
    t0, cpu0 = time.monotonic(), _children_cpu_s()
    done = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "plan", str(recipe), "--out", str(out), *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout_s,
    )
    wall = time.monotonic() - t0
    if done.returncode not in (0, 1):  # 1: a step failed validation (reported, still a plan)
        raise SystemExit(f"plan {recipe.name} failed ({done.returncode}): {done.stderr[-500:]}")
    files = sum(1 for p in out.rglob("*") if p.is_file())
    return wall, f"{files} files, {_children_cpu_s() - cpu0:.0f} CPU s, load {os.getloadavg()[0]:.1f}"


def plan_content(recipe: Path, folder: Path) -> dict:
    """What a plan folder's plan file holds, to compare plans: each stroke's label and joint
    samples, and each step's planned coverage by feature."""
    import zipfile

    from drapecell.core.plan_file import PLAN_FILE, loads_plans
    from drapecell.core.planning import PlanScene
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for

    host = plugin_host_for(recipe)
    scene = PlanScene.of(load_recipe(recipe, host=host), host)
    with zipfile.ZipFile(folder / PLAN_FILE) as z:
        plans = loads_plans(z.read("plans.pickle"), scene)
    strokes = [(s.label, s.trajectory.q) for p in plans for s in getattr(p, "strokes", [])]
    coverage = [p.metrics.get("planned_coverage", {}) for p in plans]
    return {"strokes": strokes, "coverage": coverage}


def same_plan(a: dict, b: dict) -> bool:
    import numpy as np

    return (
        [x[0] for x in a["strokes"]] == [x[0] for x in b["strokes"]]
        and all(np.array_equal(x[1], y[1]) for x, y in zip(a["strokes"], b["strokes"]))
        and a["coverage"] == b["coverage"]
    )


def coverage_text(content: dict) -> str:
    from drapecell.core.plots import percent

    values = [f"{k} {percent(v)}" for step in content["coverage"] for k, v in step.items()]
    return ", ".join(values) or "-"


def verdict_after_motion(recipe_path: Path, cache: Path, timeout_s: float = 1800.0) -> list[tuple[int, float, float]]:
    """`drapecell run` of the recipe to its end with its plan cached: per contact step (index, its
    duration [s], how long its executed-motion verdict came after the motion ended [s]: the
    step's own figure ``judged_after_motion_s``)."""
    import json

    runs = Path(tempfile.mkdtemp(prefix="bench-runs-"))
    env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(cache)}
    done = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(recipe_path), "--runs-dir", str(runs)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout_s,
    )
    (run,) = runs.iterdir()
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines() if line.strip()]
    out = [
        (e["index"], float(e.get("duration_s") or 0.0), float(e["metrics"]["judged_after_motion_s"]))
        for e in events
        if e.get("event") == "step_finished" and "judged_after_motion_s" in (e.get("metrics") or {})
    ]
    shutil.rmtree(runs, ignore_errors=True)
    if not out:
        raise SystemExit(f"drapecell run ended (exit {done.returncode}) without a judged contact step: {done.stdout[-500:]}")
    return out


def first_motion(recipe_path: Path, cache: Path, timeout_s: float = 300.0) -> float:
    """Seconds from starting `drapecell run` (plan cached) to the runtime's "moving" line (the
    driver reports the first trajectory running)."""
    import threading

    runs = Path(tempfile.mkdtemp(prefix="bench-runs-"))
    env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(cache), "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    process = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(recipe_path), "--runs-dir", str(runs)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=env,
    )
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


def primitive_figures(mould_name: str = "dome", n_poses: int = 400, seed: int = 0) -> None:
    """The contact model and the free-move check on the mould with the combined tool, at random
    poses on it (pressed up to 3 mm, held off up to 20 mm): each with its prefilter and without
    (querying every sample: the same figures), timed in this run."""
    import numpy as np

    from drapecell.core.contact.collision import MouldDistance, ToolGeometry, body_clearance, tool_geometry
    from drapecell.core.contact.force import area_stiffness, face_contact
    from drapecell.core.geometry.mesh import load_mesh
    from drapecell.core.tools import tool_faces
    from drapecell.plugins.tools import combined

    mesh = load_mesh(ROOT / "examples" / "moulds" / f"{mould_name}.ply")
    mould = MouldDistance(mesh)
    rng = np.random.default_rng(seed)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tri = f[rng.integers(0, len(f), n_poses)]
    p = np.einsum("nk,nkj->nj", rng.dirichlet(np.ones(3), n_poses), v[tri])
    nrm = np.cross(v[tri[:, 1]] - v[tri[:, 0]], v[tri[:, 2]] - v[tri[:, 0]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    poses = np.tile(np.eye(4), (n_poses, 1, 1))
    for k in range(n_poses):
        z = -nrm[k]
        x = np.cross(z, rng.normal(size=3))
        x /= np.linalg.norm(x)
        poses[k, :3, :3] = np.c_[x, np.cross(z, x), z]
        poses[k, :3, 3] = p[k] + rng.uniform(-0.003, 0.02) * nrm[k]
    tool = combined()
    print(f"\n{mould_name}, combined tool, {n_poses} poses on the mould: with the prefilter / every sample")
    for spec in tool_faces(tool):
        g = tool_geometry(tool, spec)
        times, profiles = [], []
        for flag in (True, False):
            t0 = time.perf_counter()
            profiles.append(face_contact(g, poses, mould, area_stiffness(spec), prefilter=flag))
            times.append(time.perf_counter() - t0)
        assert np.array_equal(profiles[0].force_n, profiles[1].force_n)
        whole = ToolGeometry(g.name, g.points, g.area, np.zeros(len(g.points), bool))
        # a free move's check: segments of 20 poses lifted 5-60 mm off the mould, verdict only
        lifted = poses.copy()
        lifted[:, :3, 3] -= rng.uniform(0.005, 0.06, (n_poses, 1)) * poses[:, :3, 2]
        verdicts, vt = [], []
        for flag in (True, False):
            t0 = time.perf_counter()
            verdicts.append([body_clearance(whole, lifted[a : a + 20], mould, exact_m=0.0, groups=flag).ok for a in range(0, n_poses, 20)])
            vt.append(time.perf_counter() - t0)
        assert verdicts[0] == verdicts[1]
        print(
            f"  {spec.name:<18} contact {times[0]:6.2f} s / {times[1]:6.2f} s ({times[1] / times[0]:4.1f}×)   "
            f"free-move verdict ({n_poses} lifted poses) {vt[0]:6.2f} s / {vt[1]:6.2f} s ({vt[1] / vt[0]:4.1f}×)"
        )


def _children_cpu_s() -> float:
    """CPU seconds (user + system) of this process's ended child processes (the pool's workers)."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def stamp_tile_figures(recipe_path: Path, tiles: int, workers: int) -> None:
    """The first ``tiles`` tiles of the recipe's first stamp area planned through the stamp's
    pieces, on one worker and on ``workers``, timed in this run; the strokes compared."""
    import numpy as np

    from drapecell.api import Workspace, make_face, mounted_face
    from drapecell.core.plan_parallel import fanning_out
    from drapecell.core.planning import PlanScene, initial_joints
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for
    from drapecell.skills import stamp

    host = plugin_host_for(recipe_path)
    recipe = load_recipe(recipe_path, host=host)
    ctx = PlanScene.of(recipe, host).context(0, "arm", initial_joints(recipe))
    ws = Workspace.of(ctx, "stamp")
    tool, spec = mounted_face(ctx, "stamp", "stamp")
    face = make_face(ctx, tool, spec, stamp.roll_axis(spec))
    area = next(f for f in ws.features.all() if getattr(f, "kind", "") == "flat")
    lines, half_roll, _ = stamp.tile_lines(ws, face, area, 0.15)
    params = stamp.StampParams(feature=area.id)
    print(f"{recipe_path.name}: {area.id}, the first {min(tiles, len(lines))} of its {len(lines)} tiles, {stamp.TILES_PER_PIECE} a piece")
    results, times = [], []
    for n in (1, workers):
        t0, cpu0, kids0 = time.perf_counter(), time.process_time(), _children_cpu_s()
        with fanning_out(workers=n):
            results.append(stamp._press(ws, face, area, params, lines[:tiles], half_roll, ctx.q_start, "stamp", skipped=[]))
        times.append(time.perf_counter() - t0)
        cpu, kids = time.process_time() - cpu0, _children_cpu_s() - kids0
        # CPU seconds say what the wall clock hides on a shared machine (whose scheduler may share
        # the cores between sessions, not processes): this process's, and its workers' together
        print(
            f"  {n} worker(s): {times[-1]:.1f} s, {len(results[-1])} strokes; CPU: planner {cpu:.1f} s, workers {kids:.1f} s",
            flush=True,
        )
    same = [s.label for s in results[0]] == [s.label for s in results[1]] and all(
        np.array_equal(a.trajectory.q, b.trajectory.q) for a, b in zip(results[0], results[1])
    )
    print(f"  ratio 1 / {workers} workers: {times[0] / times[1]:.2f}×; the same strokes: {'yes' if same else 'NO'}")
    if not same:
        raise SystemExit("the stamp's pieces planned on several workers differ from one worker's")


def verdict_figures(recipe: Path, timeout_s: float) -> None:
    work = Path(tempfile.mkdtemp(prefix="bench-verdict-"))
    try:
        env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(work / "cache")}
        print(f"{recipe.name}: plan (into the bench's plan cache) …", flush=True)
        planned, done = timed_plan(recipe, work / "plan", env, timeout_s, ())
        print(f"  {planned:.1f} s ({done})", flush=True)
        print(f"{recipe.name}: run to its end, plan cached …", flush=True)
        for index, elapsed, after in verdict_after_motion(recipe, work / "cache", timeout_s):
            verdict = "met" if after <= VERDICT_TARGET_S else "NOT met"
            print(
                f"  step {index}: executed in {elapsed:.1f} s; verdict {after:.2f} s after the motion ({verdict} {VERDICT_TARGET_S:.0f} s)"
            )
        print(f"load average at the end: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {len(os.sched_getaffinity(0))} cores")
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["dome_auto_drape.yaml", "tray_auto_drape.yaml"])
    parser.add_argument("--baseline-rev", default=BASELINE_REV, help="the revision whose `plan` is the serial baseline")
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)), help="worker processes of the parallel plan")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per `plan` [s]")
    parser.add_argument("--no-first-motion", action="store_true", help="skip the cached run's first motion")
    parser.add_argument(
        "--verdict",
        metavar="RECIPE",
        help="only: plan RECIPE (cached), run it to its end and print how soon after the motion its executed-motion verdict came",
    )
    parser.add_argument("--primitives", action="store_true", help="only the contact model and free-move check, prefiltered vs not")
    parser.add_argument(
        "--stamp-tiles", type=int, default=0, help="only the first N tiles of the first recipe's stamp area, 1 vs N workers"
    )
    args = parser.parse_args()
    if args.primitives:
        primitive_figures()
        return
    if args.verdict:
        verdict_figures(ROOT / "examples" / "recipes" / args.verdict, args.timeout)
        return
    if args.stamp_tiles:
        stamp_tile_figures(ROOT / "examples" / "recipes" / args.recipes[0], args.stamp_tiles, args.workers)
        return
    work = Path(tempfile.mkdtemp(prefix="bench-planning-"))
    try:
        old_env = {**os.environ, "PYTHONPATH": str(baseline_tree(args.baseline_rev, work / "baseline"))}
        cache = work / "cache"
        new_env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(cache)}
        rows = []
        for name in args.recipes:
            recipe = ROOT / "examples" / "recipes" / name
            print(f"{name}: baseline plan ({args.baseline_rev}) …", flush=True)
            before, done = timed_plan(recipe, work / f"old-{name}", old_env, args.timeout, ("--no-plan-cache",))
            print(f"  {before:.1f} s ({done})", flush=True)
            print(f"{name}: plan, 1 worker …", flush=True)
            serial, done = timed_plan(recipe, work / f"serial-{name}", new_env, args.timeout, ("--no-plan-cache", "--workers", "1"))
            print(f"  {serial:.1f} s ({done})", flush=True)
            print(f"{name}: plan, {args.workers} workers …", flush=True)
            now, done = timed_plan(recipe, work / f"new-{name}", new_env, args.timeout, ("--workers", str(args.workers)))
            print(f"  {now:.1f} s ({done})", flush=True)
            print(f"{name}: plan again (cached) …", flush=True)
            cached, done = timed_plan(recipe, work / f"cached-{name}", new_env, args.timeout)
            print(f"  {cached:.1f} s ({done})", flush=True)
            base_c, serial_c, now_c = (plan_content(recipe, work / f"{k}-{name}") for k in ("old", "serial", "new"))
            same = same_plan(serial_c, now_c)
            as_baseline = same_plan(base_c, serial_c)
            rows.append((name, before, serial, now, cached, len(base_c["strokes"]), len(now_c["strokes"]), same))
            print(
                f"  baseline {before:.1f} s, serial {serial:.1f} s, {args.workers} workers {now:.1f} s, cached {cached:.1f} s", flush=True
            )
            print(f"  strokes: baseline {len(base_c['strokes'])}, serial {len(serial_c['strokes'])}, parallel {len(now_c['strokes'])}")
            print(f"  planned coverage: baseline {coverage_text(base_c)}; parallel {coverage_text(now_c)}")
            print(f"  the serial plan is the baseline's (strokes' labels and joint samples, coverage): {'yes' if as_baseline else 'NO'}")
            if not same:
                raise SystemExit(f"{name}: the parallel plan differs from the serial plan")
        moved = None if args.no_first_motion else first_motion(ROOT / "examples" / "recipes" / args.recipes[0], cache)
        print()
        print(
            f"{'recipe':<24} {'baseline [s]':>12} {'serial [s]':>10} {'parallel [s]':>12} {'ratio':>7} {'serial ratio':>12} {'cached [s]':>10} "
            f"{'strokes':>9} {'same':>5} {'target':>10}"
        )
        for name, before, serial, now, cached, n_base, n_now, same in rows:
            target = TARGETS_S.get(name)
            verdict = "-" if target is None else f"{'met' if now <= target else 'NOT met'} {target:.0f}"
            print(
                f"{name:<24} {before:>12.1f} {serial:>10.1f} {now:>12.1f} {before / now:>6.2f}× {before / serial:>11.2f}× {cached:>10.1f} "
                f"{n_base:>4}/{n_now:<4} {'yes' if same else 'NO':>5} {verdict:>10}"
            )
        print(
            "(ratio: baseline / parallel; serial ratio: baseline / serial, both in one process; strokes: baseline / parallel; "
            "same: the parallel plan is the serial plan)"
        )
        print(f"load average at the end: {' '.join(f'{x:.1f}' for x in os.getloadavg())} on {len(os.sched_getaffinity(0))} cores")
        if moved is not None:
            print(f"\n`drapecell run {args.recipes[0]}` with its plan cached: first motion {moved:.1f} s after the command started")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
