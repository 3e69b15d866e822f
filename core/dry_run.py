"""`drapecell plan`: plan every step of a recipe without a cell, validate, and write the plan folder.

It plans exactly as `drapecell run` does (core.planning), from the recipe's start pose, then
checks every trajectory with the one validation function at the TCP it was planned for (each
face of a combined tool has its own, core/plan_checks.py), and what the plan sends to other
devices (a grid tool's strokes) as their drivers will (``Plan.device_checks``). The folder holds
the plan file that `drapecell run --plan DIR` executes (``plan.drapecell``, content-hashed over
what it was planned from; docs/plan-file.md), ``plan.json`` (a line per step) and, per step, its
trajectories (one ``trajectories.npz``), the validation reports and one summary picture — so a
recipe is reviewed before it moves, and the reviewed plan is the one that runs.

An unchanged recipe is not planned again: its plan comes from the plan cache
(core/plan_cache.py). The folder is written beside its final place and renamed into it, so an
interrupted `plan` leaves the previous folder (or none), never a half-written one.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import plan_cache, progress
from .motion.kinematics import BatchKinematics
from .motion.plots import plot_step_summary
from .npz import savez_fast
from .plan_checks import RobotsByTcp, check_plan, first_failure
from .plan_file import PLAN_FILE, load_plan, read_manifest, save_plan
from .plan_hash import plan_inputs, plan_key, what_changed
from .planning import PlanScene, initial_joints, plan_steps
from .recipe import load_recipe
from .runtime import plugin_host_for

START_TOLERANCE_RAD = 1e-6  # a cached plan is reused only from the same start pose


@dataclass
class StepPreview:
    index: int
    skill: str
    trajectories: int
    duration_s: float
    ok: bool
    worst: str
    summary: str
    device_motions: str = ""  # motions for devices beside the arm, per device ("3 grid"), checked as their drivers will


def _count_by_device(checks: list[dict]) -> str:
    names = [c["device"] for c in checks]
    return ", ".join(f"{names.count(name)} {name}" for name in dict.fromkeys(names))


def cached_plans(
    key: str,
    scene: PlanScene,
    inputs: dict[str, str],
    q_starts: dict[str, np.ndarray] | None,
    tolerance_rad: float = START_TOLERANCE_RAD,
):
    """(plan file, plans, manifest) from the plan cache when an entry for ``key`` starts where
    ``q_starts`` stand (any start with None); else None (a damaged or stale entry is ignored)."""
    from .plan_file import start_mismatch

    path = plan_cache.lookup(key)
    if path is None:
        return None
    try:
        manifest = read_manifest(path)
        if what_changed(manifest.inputs, inputs) or (q_starts is not None and start_mismatch(manifest, q_starts, tolerance_rad)):
            return None
        manifest, plans = load_plan(path, scene, inputs)
        return path, plans, manifest
    except Exception:  # noqa: BLE001 - a cache entry that does not load is planned again
        return None


def dry_run(
    recipe_path: Path, out_dir: Path, *, use_cache: bool = True, on_progress: Callable[[str, dict], None] = lambda phase, data: None
) -> list[StepPreview]:
    host = plugin_host_for(recipe_path)
    recipe = load_recipe(recipe_path, host=host)
    arms = {d.name for d in recipe.model.cell.drivers if d.kind == "cobot"}
    start = initial_joints(recipe)
    q_starts = {name: start for name in arms}
    scene = PlanScene.of(recipe, host)
    inputs = plan_inputs(recipe, host)
    key = plan_key(inputs)
    hit = cached_plans(key, scene, inputs, q_starts) if use_cache else None
    if hit is not None:
        plans = hit[1]
    else:
        with progress.tracking(lambda p: on_progress("planning", p.as_dict()), len(recipe.model.steps)):
            plans = plan_steps(recipe, q_starts, host, scene=scene)
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    work = out_dir.with_name(f".{out_dir.name}.writing-{os.getpid()}")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir()
    try:
        previews, verdicts = _write_folder(work, plans, scene, on_progress)
        (work / "plan.json").write_text(json.dumps([p.__dict__ for p in previews], indent=2) + "\n")
        if hit is not None:  # the cached file itself: byte for byte the plan that was reviewed before
            shutil.copyfile(hit[0], work / PLAN_FILE)
        else:
            save_plan(work / PLAN_FILE, plans, scene, inputs, q_starts, verdicts)
        (work / "plan_source.txt").write_text(("plan cache: " + str(hit[0]) if hit else "planned") + f"\nkey {key}\n")
        _replace_dir(work, out_dir)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if hit is None and use_cache:
        plan_cache.store(key, out_dir / PLAN_FILE)
    return previews


def _replace_dir(new: Path, target: Path) -> None:
    """Put ``new`` where ``target`` is, the old one removed only once the new one is in place."""
    old = target.with_name(f".{target.name}.old-{os.getpid()}")
    if target.exists():
        os.replace(target, old)
    os.replace(new, target)
    shutil.rmtree(old, ignore_errors=True)


def _write_folder(out_dir: Path, plans, scene: PlanScene, on_progress) -> tuple[list[StepPreview], list[str]]:
    """Each step's folder (trajectories, summary picture, checks); the previews and each step's
    check verdict (:func:`first_failure`, kept in the plan file's manifest)."""
    robots = RobotsByTcp(scene.robot)
    mould = scene.mould
    previews, verdicts = [], []
    for i, plan in enumerate(plans):
        step_dir = out_dir / f"step{i}_{plan.skill}"
        step_dir.mkdir(exist_ok=True)
        on_progress("checking", {"step": i, "done": 0, "total": len(plan.trajectories)})
        reports = check_plan(plan, robots, scene.tools)
        verdicts.append(first_failure(reports))
        arrays: dict[str, np.ndarray] = {}
        positions, caps, references = [], [], []
        for k, traj in enumerate(plan.trajectories):
            arrays.update({f"q{k}": traj.q, f"dq{k}": traj.dq, f"ddq{k}": traj.ddq, f"dt{k}": np.array(traj.dt)})
            extra = plan.validation[k] if k < len(plan.validation) else {}
            positions.append(BatchKinematics(robots.at(plan.tcp_of(k, scene.tools))).tcp_positions(traj.q))
            caps.append(extra.get("tcp_speed_limit"))
            references.append(extra.get("reference_path"))
        if plan.trajectories:
            arrays["joint_names"] = np.array(plan.trajectories[0].joint_names)
            savez_fast(step_dir / "trajectories.npz", arrays)
            plot_step_summary(
                step_dir / "summary.png",
                f"step {i} ({plan.skill})",
                plan.trajectories,
                positions,
                caps,
                references=references,
                mould_vertices=mould.mesh.vertices if mould is not None else None,
                mould_triangles=mould.mesh.faces if mould is not None else None,
            )
        (step_dir / "validation.json").write_text(json.dumps(reports, indent=2, default=float) + "\n")
        devices = plan.device_checks()
        if devices:
            (step_dir / "devices.json").write_text(json.dumps(devices, indent=2) + "\n")
        failures = [c for r in reports for c in r["checks"] if not c["ok"]]
        worst = (
            ""
            if not failures
            else f"{failures[0]['name']}: {failures[0]['worst']:.4g} > {failures[0]['limit']:.4g} at sample {failures[0]['sample']}"
        )
        refused = [d for d in devices if not d["ok"]]
        if refused and not worst:
            worst = f"{refused[0]['device']} {refused[0]['motion']}: {refused[0]['problem']}"
        previews.append(
            StepPreview(
                i,
                plan.skill,
                len(plan.trajectories),
                plan.duration,
                not failures and not refused,
                worst,
                plan.summary,
                _count_by_device(devices),
            )
        )
        on_progress("checking", {"step": i, "done": len(plan.trajectories), "total": len(plan.trajectories)})
    return previews, verdicts
