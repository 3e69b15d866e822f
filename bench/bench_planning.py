"""Planning benchmark: `drapecell plan` before and now, a cached `plan`, and how soon `drapecell
run` moves when the recipe's plan is cached.

Run: .venv/bin/python bench/bench_planning.py [--recipes dome_auto_drape.yaml tray_auto_drape.yaml]
                                              [--baseline-rev REV]

For each recipe, in this one run and on this machine's present load:

- before: `drapecell plan RECIPE` of the baseline revision (``--baseline-rev``, by default the
  last revision before plan files: the same planner, three PNGs per trajectory), extracted from
  this repository with `git archive` and run from there;
- now: `drapecell plan RECIPE` of this tree, with an empty plan cache (it plans), and again
  (the plan from the cache);
- the ratios before / now and before / cached.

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
BASELINE_REV = "1b4e6ed"  # the planner before plan files, progress and the one-picture plan folder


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


def timed_plan(recipe: Path, out: Path, env: dict, timeout_s: float) -> tuple[float, str]:
    t0 = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "plan", str(recipe), "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout_s,
    )
    wall = time.monotonic() - t0
    if done.returncode not in (0, 1):  # 1: a step failed validation (reported, still a plan)
        raise SystemExit(f"plan {recipe.name} failed ({done.returncode}): {done.stderr[-500:]}")
    files = sum(1 for p in out.rglob("*") if p.is_file())
    return wall, f"{files} files"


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["dome_auto_drape.yaml", "tray_auto_drape.yaml"])
    parser.add_argument("--baseline-rev", default=BASELINE_REV, help="the revision whose `plan` is the baseline")
    parser.add_argument("--timeout", type=float, default=3600.0, help="per `plan` [s]")
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench-planning-"))
    try:
        old_env = {**os.environ, "PYTHONPATH": str(baseline_tree(args.baseline_rev, work / "baseline"))}
        cache = work / "cache"
        new_env = {**os.environ, "DRAPECELL_PLAN_CACHE": str(cache)}
        rows = []
        for name in args.recipes:
            recipe = ROOT / "examples" / "recipes" / name
            print(f"{name}: baseline plan …", flush=True)
            before, before_files = timed_plan(recipe, work / f"old-{name}", old_env, args.timeout)
            print(f"{name}: plan …", flush=True)
            now, now_files = timed_plan(recipe, work / f"new-{name}", new_env, args.timeout)
            print(f"{name}: plan again (cached) …", flush=True)
            cached, _ = timed_plan(recipe, work / f"cached-{name}", new_env, args.timeout)
            rows.append((name, before, before_files, now, now_files, cached))
            print(f"  before {before:.1f} s ({before_files}), now {now:.1f} s ({now_files}), cached {cached:.1f} s", flush=True)
        moved = first_motion(ROOT / "examples" / "recipes" / args.recipes[0], cache)
        print()
        print(f"{'recipe':<26} {'before [s]':>10} {'files':>11} {'now [s]':>8} {'files':>9} {'ratio':>6} {'cached [s]':>10} {'ratio':>6}")
        for name, before, before_files, now, now_files, cached in rows:
            print(
                f"{name:<26} {before:>10.1f} {before_files:>11} {now:>8.1f} {now_files:>9} {before / now:>5.2f}× "
                f"{cached:>10.1f} {before / cached:>5.1f}×"
            )
        print(f"\n`drapecell run {args.recipes[0]}` with its plan cached: first motion {moved:.1f} s after the command started")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
