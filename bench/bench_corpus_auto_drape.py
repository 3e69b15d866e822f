"""auto_drape with the combined tool, end to end on the sim cell, on corpus moulds the examples do
not have: each mould written as a user brings it (a CAD-style or decimated STL in millimetres, or
STEP), placed in front of the arm by a rule (not by hand), run with ``drapecell run``, and judged
from the run's own record: the features the robot was given and the executed coverage of each.

    .venv/bin/python bench/bench_corpus_auto_drape.py [--moulds hat_1:cad z_2:decimated c_3:step]
                                                      [--seed 0] [--out DIR] [--plan-only] [--sim-speed 20]

Placement rule: the mould's longer horizontal side along the base y axis, the centre of its
footprint ``REACH_X_M`` in front of the arm (toward -x), its lowest point ``FLOOR_Z_M`` below the
arm's base. A mould that does not fit the arm's reach there fails its row (said so), it is not
moved by hand. Exit 1 when a run did not succeed or a given feature was not covered 100 % (with
``--plan-only``: not planned, or not planned to cover 100 %).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from drapecell.core.geometry import corpus as C
from drapecell.core.geometry.mesh import load_mesh
from drapecell.core.robot import pose_from_xyz_rpy
from drapecell.core.view.replay import read_events

REACH_X_M = -0.62  # the footprint's centre, in front of the arm (base frame) [m]
FLOOR_Z_M = -0.3  # the mould's lowest point below the arm's base [m]
DEFAULT = ["hat_1:cad", "z_2:decimated", "c_3:step"]


def write_mould(name: str, form: str, seed: int, out: Path) -> tuple[Path, str]:
    """The mould file as a user brings it (the corpus's own writer: STL in millimetres, STEP), and
    the ``units`` its recipe must say."""
    if name not in {m.name for m in C.corpus(seed)}:
        raise SystemExit(f"no corpus mould {name!r} for seed {seed} (names: {', '.join(m.name for m in C.corpus(seed))})")
    if form != "step" and form not in C.STYLES:
        raise SystemExit(f"{name}:{form}: form must be step or one of {', '.join(C.STYLES)}")
    C.write_corpus(out, seed, [name])
    if form == "step":
        return out / f"{name}.step", "m"  # a STEP file says its own units
    return out / f"{name}.{form}.stl", "mm"


def placement(path: Path, units: str) -> str:
    """The recipe's ``pose`` by the placement rule (see the module's docstring)."""
    v = np.asarray(load_mesh(path, units=units).vertices)
    lo, hi = v.min(axis=0), v.max(axis=0)
    yaw_deg = 90.0 if (hi[0] - lo[0]) > (hi[1] - lo[1]) else 0.0
    R = pose_from_xyz_rpy([0.0, 0.0, 0.0], np.radians([0.0, 0.0, yaw_deg]))[:3, :3]
    anchor = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    p = np.array([REACH_X_M, 0.0, FLOOR_Z_M]) - R @ anchor
    return f"{{position: [{p[0]:.4f}, {p[1]:.4f}, {p[2]:.4f}], rpy_deg: [0, 0, {yaw_deg:g}]}}"


def recipe_text(name: str, mesh: Path, units: str, pose: str, sim_speed: int) -> str:
    unit_line = f"  units: {units}\n" if mesh.suffix.lower() != ".step" else ""
    return (
        f"version: 1\nname: corpus-{name.replace('_', '-')}\ncell:\n  id: sim\n  robot: ur10\n  tool: combined\n  sim_speed: {sim_speed:g}\n"
        f"  drivers:\n    - {{kind: cobot, name: arm, backend: sim}}\n  initial_joints_deg: [0, -90, 90, -90, -90, 0]\n"
        f"mould:\n  mesh: {mesh}\n{unit_line}  pose: {pose}\nsteps:\n  - skill: auto_drape\n"
    )


def planned_metrics(plan_dir: Path, recipe: Path) -> dict:
    """The auto_drape step's metrics as planned (its planned coverage of every feature the robot
    is given, its order), read from the plan file ``drapecell plan`` wrote."""
    import zipfile

    from drapecell.core.plan_file import loads_plans, plan_file_of
    from drapecell.core.planning import PlanScene
    from drapecell.core.plugins import load_plugins
    from drapecell.core.recipe import load_recipe

    host = load_plugins()
    scene = PlanScene.of(load_recipe(recipe, host=host), host)
    with zipfile.ZipFile(plan_file_of(plan_dir)) as z:
        return loads_plans(z.read("plans.pickle"), scene)[0].metrics


def first_events(run_dir: Path) -> dict[str, dict]:
    """Each kind of event's first occurrence in the run record."""
    out: dict[str, dict] = {}
    for e in read_events(run_dir):
        out.setdefault(e["event"], e)
    return out


def run_one(spec: str, seed: int, out: Path, plan_only: bool, sim_speed: int) -> dict:
    name, _, form = spec.partition(":")
    form = form or "cad"
    folder = out / name
    folder.mkdir(parents=True, exist_ok=True)
    began = time.monotonic()
    mesh, units = write_mould(name, form, seed, folder)
    pose = placement(mesh, units)
    recipe = folder / "recipe.yaml"
    recipe.write_text(recipe_text(name, mesh, units, pose, sim_speed))
    row = {"mould": name, "form": form, "pose": pose, "recipe": str(recipe)}
    cli = [sys.executable, "-m", "drapecell.core.cli"]
    if plan_only:
        cmd = [*cli, "plan", str(recipe), "--out", str(folder / "plan"), "--no-plan-cache"]
    else:
        cmd = [*cli, "run", str(recipe), "--runs-dir", str(folder / "runs"), "--no-plan-cache"]
    done = subprocess.run(cmd, capture_output=True, text=True)
    row["rc"], row["wall_s"] = done.returncode, round(time.monotonic() - began, 1)
    row["last_lines"] = (done.stdout + done.stderr).strip().splitlines()[-3:]
    if plan_only:
        if done.returncode == 0:
            metrics = planned_metrics(folder / "plan", recipe)
            row["planned_coverage"] = metrics.get("planned_coverage", {})
            row["human"] = [o["feature"] for o in metrics.get("human", [])]
        return row
    runs = sorted((folder / "runs").glob("*")) if (folder / "runs").exists() else []
    if not runs:
        return row
    seen = first_events(runs[-1])
    ready = seen.get("step_ready", {}).get("metrics", {})
    finished = seen.get("step_finished", {})
    row["status"] = seen.get("run_finished", {}).get("status", "none")
    row["summary"] = seen.get("step_ready", {}).get("summary", "")
    row["given"] = sorted(ready.get("planned_coverage", {}))
    row["executed_coverage"] = finished.get("metrics", {}).get("coverage", {})
    row["other_tool"] = [o["feature"] for o in ready.get("other_tool", [])]
    row["human"] = [o["feature"] for o in ready.get("human", [])]
    row["planning_s"] = round(seen["step_ready"]["t"] - seen["step_planning"]["t"], 1) if "step_ready" in seen else None
    row["motion_planned_s"] = round(seen.get("step_ready", {}).get("duration_s", float("nan")), 1)  # at 1×
    row["judged_after_motion_s"] = finished.get("metrics", {}).get("judged_after_motion_s")
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moulds", nargs="*", default=DEFAULT, help="NAME:FORM, FORM one of step, uniform, cad, decimated")
    ap.add_argument("--seed", type=int, default=0, help="the corpus's seed")
    ap.add_argument("--out", type=Path, default=None, help="where moulds, recipes and runs go (default: a temporary folder)")
    ap.add_argument("--plan-only", action="store_true", help="plan each recipe (drapecell plan), no cell")
    ap.add_argument("--sim-speed", type=int, default=20, help="the sim arm's speed-up over real time (the examples' 20)")
    args = ap.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="drapecell-corpus-drape-"))
    print(f"corpus auto_drape: {', '.join(args.moulds)}; files in {out}", flush=True)
    failed = False
    for spec in args.moulds:
        row = run_one(spec, args.seed, out, args.plan_only, args.sim_speed)
        if args.plan_only:
            planned = row.get("planned_coverage", {})
            short = {f: c for f, c in planned.items() if c < 1.0}
            print(
                f"{row['mould']} ({row['form']}): plan rc {row['rc']} in {row['wall_s']} s; pose {row['pose']}; "
                f"given {len(planned)}: planned coverage min {min(planned.values(), default=float('nan')) * 100:.2f} %"
                f"{' short: ' + str(short) if short else ''}; for the person {row.get('human', [])}; {' | '.join(row['last_lines'])}",
                flush=True,
            )
            failed |= row["rc"] != 0 or not planned or bool(short)
            continue
        cov = row.get("executed_coverage", {})
        given = row.get("given", [])
        short = {f: c for f, c in cov.items() if c < 1.0}
        ok = row["rc"] == 0 and row.get("status") == "succeeded" and given and not short and set(cov) == set(given)
        failed |= not ok
        print(
            f"{row['mould']} ({row['form']}): {row.get('status', 'no record')} in {row['wall_s']} s (planning "
            f"{row.get('planning_s')} s, motion {row.get('motion_planned_s')} s at 1×, verdict "
            f"{row.get('judged_after_motion_s')} s after the motion); "
            f"{row.get('summary', '')}; given {len(given)}: executed coverage min "
            f"{min(cov.values(), default=float('nan')) * 100:.2f} %{' short: ' + str(short) if short else ''}; "
            f"for another tool {row.get('other_tool', [])}, for the person {row.get('human', [])}"
            + ("" if ok else f"; last lines: {' | '.join(row['last_lines'])}"),
            flush=True,
        )
        (out / f"{row['mould']}.json").write_text(json.dumps(row, indent=1) + "\n")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
