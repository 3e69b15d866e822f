"""`drapecell plan`: plan every step of a recipe without a cell, validate, and draw it.

It plans exactly as `drapecell run` does (core.planning), from the recipe's start pose, then
checks every trajectory with the one validation function at the TCP it was planned for (each
face of a combined tool has its own), and what the plan sends to other devices (a grid tool's
strokes) as their drivers will (``Plan.device_checks``), and writes, per step, the
trajectories, the validation reports and pictures — so a recipe is reviewed before it moves.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .motion.validate import validate_trajectory
from .planning import initial_joints, load_mould, plan_steps
from .recipe import load_recipe
from .robot import RobotModel, load_robot
from .runtime import plugin_host_for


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


def dry_run(recipe_path: Path, out_dir: Path) -> list[StepPreview]:
    host = plugin_host_for(recipe_path)
    recipe = load_recipe(recipe_path, host.skills(), host.driver_backends())
    arms = {d.name for d in recipe.model.cell.drivers if d.kind == "cobot"}
    start = initial_joints(recipe)
    plans = plan_steps(recipe, {name: start for name in arms}, host)
    bare = load_robot(recipe.model.cell.robot)
    tools = host.offered("tool")
    mould = load_mould(recipe)
    out_dir.mkdir(parents=True, exist_ok=True)
    previews = []
    from .motion.plots import write_motion_plots

    robots: dict[bytes, RobotModel] = {}

    def robot_at(T_flange_tcp: np.ndarray) -> RobotModel:
        key = np.round(T_flange_tcp, 12).tobytes()
        if key not in robots:
            robots[key] = RobotModel(bare.name, bare.urdf, T_flange_tcp=T_flange_tcp)
        return robots[key]

    for i, plan in enumerate(plans):
        step_dir = out_dir / f"step{i}_{plan.skill}"
        step_dir.mkdir(exist_ok=True)
        reports = []
        for k, traj in enumerate(plan.trajectories):
            robot = robot_at(plan.tcp_of(k, tools))
            extra = plan.validation[k] if k < len(plan.validation) else {}
            report = validate_trajectory(traj, robot.limits, robot=robot, **extra)
            reports.append({"trajectory": k, "id": traj.id, "duration_s": traj.duration, **report.as_dict()})
            np.savez_compressed(step_dir / f"trajectory{k}.npz", q=traj.q, dq=traj.dq, ddq=traj.ddq, dt=traj.dt,
                                joint_names=np.array(traj.joint_names))
            reference = extra.get("reference_path")
            write_motion_plots(step_dir, traj, robot=robot, tcp_speed_limit=extra.get("tcp_speed_limit"),
                               reference_path=reference,
                               mould_vertices=mould.mesh.vertices if mould is not None else None,
                               mould_triangles=mould.mesh.faces if mould is not None else None, prefix=f"trajectory{k}_")
        (step_dir / "validation.json").write_text(json.dumps(reports, indent=2, default=float) + "\n")
        devices = plan.device_checks()
        if devices:
            (step_dir / "devices.json").write_text(json.dumps(devices, indent=2) + "\n")
        failures = [c for r in reports for c in r["checks"] if not c["ok"]]
        worst = "" if not failures else f"{failures[0]['name']}: {failures[0]['worst']:.4g} > {failures[0]['limit']:.4g} at sample {failures[0]['sample']}"
        refused = [d for d in devices if not d["ok"]]
        if refused and not worst:
            worst = f"{refused[0]['device']} {refused[0]['motion']}: {refused[0]['problem']}"
        previews.append(StepPreview(i, plan.skill, len(plan.trajectories), plan.duration, not failures and not refused,
                                    worst, plan.summary, _count_by_device(devices)))
    (out_dir / "plan.json").write_text(json.dumps([p.__dict__ for p in previews], indent=2) + "\n")
    return previews
