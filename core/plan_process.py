"""Planning in a child process: the runtime's own process (its zenoh session, the state stream it
receives, the commands it sends) never shares a Python interpreter with minutes of planning.

The runtime starts ``python -m drapecell.core.plan_process`` with the recipe and each arm's start
pose; the child plans every step exactly as `drapecell plan` does (core/planning.py), writes the
plan file (core/plan_file.py, atomically) and reports on its stdout, one JSON object a line:
``{"progress": {...}}`` (core/progress.py's snapshot), then ``{"done": PATH}`` or
``{"error": MESSAGE, "kind": "planning" | "input"}``. The child runs at a lowered priority, and ends
when its parent goes away (its stdin closes) — so neither a slow plan nor a dead runtime leaves
a planner running. Ending it (Ctrl-C, SIGTERM) leaves no plan file: the file appears only
complete, by rename, and the parent removes the child's temporary folder.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .errors import DrapecellError, PlanningError

PROGRESS_PERIOD_S = 0.25  # the child reports at most this often (and at every step and feature change)


def plan_in_child(
    recipe_path: Path, q_starts: dict[str, np.ndarray], on_progress: Callable[[dict], None], *, log_path: Path | None = None
) -> tuple[Path, Callable[[], None]]:
    """Plan ``recipe_path`` in a child process; returns (the plan file, a cleanup to call once it
    has been read). Raises PlanningError with the planner's message, DrapecellError when the
    child failed otherwise; any exception (an interrupt) ends the child at once and cleans up."""
    work = Path(tempfile.mkdtemp(prefix="drapecell-plan-"))
    out = work / "plan.drapecell"
    log = open(log_path or work / "planner.log", "w")
    args = [
        sys.executable,
        "-m",
        "drapecell.core.plan_process",
        "--recipe",
        str(recipe_path),
        "--out",
        str(out),
        "--q-starts",
        json.dumps({arm: [float(v) for v in q] for arm, q in q_starts.items()}),
    ]
    child = subprocess.Popen(
        args, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )

    def cleanup() -> None:
        shutil.rmtree(work, ignore_errors=True)

    result: dict = {}
    try:
        assert child.stdout is not None
        for line in child.stdout:
            try:
                message = json.loads(line)
            except ValueError:
                continue
            if "progress" in message:
                on_progress(message["progress"])
            else:
                result = message
        code = child.wait()
    except BaseException:
        _end(child)
        log.close()
        cleanup()
        raise
    finally:
        if child.stdin is not None:
            child.stdin.close()
    log.close()
    if "done" in result and code == 0 and out.is_file():
        return out, cleanup
    cleanup_text = ""
    if "error" not in result:
        path = log_path or work / "planner.log"
        lines = [x for x in path.read_text(errors="replace").splitlines() if x.strip()] if path.is_file() else []
        cleanup_text = lines[-1] if lines else ""
    cleanup()
    if result.get("kind") == "planning":
        raise PlanningError(result["error"])
    if "error" in result:
        raise DrapecellError(result["error"])
    raise DrapecellError(f"the planning process ended with exit code {code}" + (f": {cleanup_text}" if cleanup_text else ""))


def _end(child: subprocess.Popen) -> None:
    """End the child now: SIGTERM, then SIGKILL if it has not gone within a second."""
    if child.poll() is not None:
        return
    child.terminate()
    try:
        child.wait(timeout=1.0)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


def _exit_with_parent() -> None:
    """Exit at once when the parent closes our stdin (it finished with us, or it died)."""

    def watch() -> None:
        try:
            sys.stdin.read()
        finally:
            os._exit(1)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _child(recipe_path: Path, out: Path, q_starts: dict[str, list[float]]) -> int:
    from . import progress
    from .plan_checks import plan_verdicts
    from .plan_file import save_plan
    from .plan_hash import plan_inputs
    from .planning import PlanScene, plan_steps
    from .realtime import defer_this_thread
    from .recipe import load_recipe
    from .runtime import plugin_host_for

    lock = threading.Lock()
    last = {"t": 0.0, "key": None}

    def send(message: dict) -> None:
        with lock:
            sys.stdout.write(json.dumps(message, default=float) + "\n")
            sys.stdout.flush()

    def report(p: progress.PlanProgress) -> None:
        key = (p.step, p.features, p.features_done)
        now = time.monotonic()
        if key != last["key"] or now - last["t"] >= PROGRESS_PERIOD_S:
            last["t"], last["key"] = now, key
            send({"progress": p.as_dict()})

    try:
        host = plugin_host_for(recipe_path)
        recipe = load_recipe(recipe_path, host=host)
        scene = PlanScene.of(recipe, host)
        inputs = plan_inputs(recipe, host)
        starts = {arm: np.asarray(q, dtype=float) for arm, q in q_starts.items()}
        defer_this_thread()  # loaded at normal priority, as the runtime loads; planned deferring to the cell's processes
        with progress.tracking(report, len(recipe.model.steps)):
            plans = plan_steps(recipe, starts, host, scene=scene)
        save_plan(out, plans, scene, inputs, starts, plan_verdicts(plans, scene.robot, scene.tools))
    except PlanningError as exc:
        send({"error": str(exc), "kind": "planning"})
        return 3
    except DrapecellError as exc:
        send({"error": str(exc), "kind": "input"})
        return 2
    send({"done": str(out)})
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drapecell.core.plan_process", description=__doc__.splitlines()[0])
    parser.add_argument("--recipe", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--q-starts", required=True, help="JSON: arm name → start joints [rad]")
    args = parser.parse_args(argv)
    _exit_with_parent()
    return _child(args.recipe, args.out, json.loads(args.q_starts))


if __name__ == "__main__":
    sys.exit(main())
