"""A run record, replayed into the cell's picture: the same entities a live view logs, at the
instants the record holds (the senders' clocks), so the viewer's timeline seeks through the run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import DrapecellError
from .scene import CellPicture, coverage_from_record, grid_from_record, mould_from_record, reduced_margin

PLANNED_PATH_PERIOD_S = 0.02  # planned TCP paths are drawn through one sample per this long [s]
BATCH_S = 0.1  # streams are drawn in windows this long [s], as the live view batches them


def read_events(run_dir: Path) -> list[dict]:
    """The record's event log; a torn last line (a run killed while writing) is left out."""
    events = []
    for line in (Path(run_dir) / "events.jsonl").read_text(encoding="utf-8").splitlines():
        try:
            events.append(json.loads(line))
        except ValueError:
            continue
    return events


def check_run_dir(run_dir: Path) -> Path:
    """A run record's directory, or DrapecellError naming what is missing."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise DrapecellError(f"{run_dir}: no such run record (a directory under runs/)")
    for name in ("events.jsonl", "recipe.yaml"):
        if not (run_dir / name).is_file():
            raise DrapecellError(f"{run_dir}: not a run record ({name} is missing)")
    return run_dir


def robot_of(run_dir: Path) -> str:
    from ruamel.yaml import YAML

    raw = YAML(typ="safe").load((Path(run_dir) / "recipe.yaml").read_text(encoding="utf-8"))
    robot = (raw.get("cell") or {}).get("robot", "ur10") if isinstance(raw, dict) else "ur10"
    return str(robot)


def ssm_overrides(run_dir: Path) -> dict:
    try:
        return json.loads((Path(run_dir) / "safety_monitor.json").read_text(encoding="utf-8")).get("ssm", {})
    except (OSError, ValueError):
        return {}


def planned_paths(planned: dict, robot) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """(TCP paths of each planned trajectory, the plan's tool reference paths), M × 3 [m] in base.

    ``planned`` is a ``planned_step<i>.npz``'s arrays; ``robot`` the bare-flange RobotModel (a
    trajectory's own flange→TCP transform, where the plan has one, is applied here)."""
    tcp_paths, k = [], 0
    while f"q{k}" in planned:
        q = np.asarray(planned[f"q{k}"])
        dt = float(planned[f"dt{k}"])
        step = max(1, int(round(PLANNED_PATH_PERIOD_S / dt))) if dt > 0 else 1
        rows = np.unique(np.r_[np.arange(0, len(q), step), len(q) - 1])
        T_flange_tcp = np.asarray(planned.get(f"tcp_from_flange{k}", np.eye(4)))
        tcp_paths.append(np.array([(robot.fk(q[r]) @ T_flange_tcp)[:3, 3] for r in rows]))
        k += 1
    tool_paths, m = [], 0
    while f"tool_path{m}" in planned:
        tool_paths.append(np.asarray(planned[f"tool_path{m}"]))
        m += 1
    return tcp_paths, tool_paths


def load_arrays(path: Path) -> dict | None:
    """A .npz file's arrays (None when it is not there)."""
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def replay(run_dir: Path, rec) -> CellPicture:
    """Log the whole record ``run_dir`` into the rerun recording stream ``rec``."""
    from ..robot import load_robot

    run_dir = check_run_dir(run_dir)
    robot = robot_of(run_dir)
    picture = CellPicture(rec, robot=robot, reduced_margin_m=reduced_margin(ssm_overrides(run_dir)))
    mould = mould_from_record(run_dir)
    if mould is not None:
        picture.log_mould(*mould)
    events = read_events(run_dir)
    kinematics = load_robot(robot)
    arms = sorted(p.name[len("executed_") : -4] for p in run_dir.glob("executed_*.npz"))
    executed = {arm: load_arrays(run_dir / f"executed_{arm}.npz") for arm in arms}
    for arm, ex in executed.items():
        if "tcp" not in ex:  # a record from before the TCP pose was kept: the bare flange's
            ex["tcp"] = np.array([kinematics.fk(q)[:3, 3] for q in ex["q"]])
    safety = load_arrays(run_dir / "safety.npz")
    geometry = grid_from_record(run_dir)
    grids = {}
    if geometry is not None:
        for path in sorted(run_dir.glob("grid_*.npz")):
            strokes = load_arrays(path)
            order_g = np.argsort(strokes["t"], kind="stable")
            grids[path.stem[len("grid_") :]] = {k: v[order_g] for k, v in strokes.items()}
    sparse: list[tuple[float, int, str, object]] = [(float(e["t"]), 0, "event", e) for e in events]
    humans = load_arrays(run_dir / "humans.npz")
    if humans is not None:
        ends = np.cumsum(humans["count"])
        for k in range(len(humans["t"])):
            start = ends[k] - humans["count"][k]
            sparse.append(
                (
                    float(humans["t"][k]),
                    1,
                    "people",
                    (str(humans["sensor"][k]), humans["points"][start : ends[k]], [str(p) for p in humans["person"][start : ends[k]]]),
                )
            )
    for path in sorted(run_dir.glob("camera_*.npz")):
        frames = load_arrays(path)
        for k in range(len(frames["t"])):
            sparse.append((float(frames["t"][k]), 2, "camera", (path.stem[len("camera_") :], frames, k)))
    sparse.sort(key=lambda item: (item[0], item[1]))
    times = [ex["t"] for ex in executed.values()] + ([safety["t"]] if safety is not None else [])
    times += [g["t"] for g in grids.values()]
    times += [np.array([item[0] for item in sparse])]
    every = np.concatenate(times) if times else np.zeros(0)
    if not len(every):
        return picture
    # in windows of BATCH_S, in time order, as a live view draws them (only the windows that hold
    # something: a record may have long gaps)
    t_min = every.min()
    window = lambda t: np.floor((np.asarray(t, dtype=float) - t_min) / BATCH_S).astype(np.int64)  # noqa: E731
    windows = np.unique(window(every))
    order = {arm: np.argsort(ex["t"], kind="stable") for arm, ex in executed.items()}
    executed = {arm: {k: (v if k == "joint_names" else v[order[arm]]) for k, v in ex.items()} for arm, ex in executed.items()}
    ids = {arm: window(ex["t"]) for arm, ex in executed.items()}  # non-decreasing: the times are sorted
    safety_ids = window(safety["t"]) if safety is not None else None
    sparse_ids = window([item[0] for item in sparse])
    grid_ids = {name: window(g["t"]) for name, g in grids.items()}
    holder = arms[0] if arms else None  # the arm the mounted tool is on
    k_sparse = 0
    for w in windows:
        for arm, ex in executed.items():
            a, b = np.searchsorted(ids[arm], [w, w + 1])
            if b > a:
                picture.log_states(arm, ex["t"][a:b], ex["q"][a:b], ex["tcp"][a:b])
        if safety is not None:
            a, b = np.searchsorted(safety_ids, [w, w + 1])
            if b > a:
                picture.log_safety(
                    safety["t"][a:b],
                    safety["zone"][a:b],
                    safety["speed_scale"][a:b],
                    [None if np.isnan(d) else float(d) for d in safety["min_distance"][a:b]],
                    safety["separation_required"][a:b],
                    device=arms[0] if arms else "arm",
                )
        for name, g in grids.items():
            a, b = np.searchsorted(grid_ids[name], [w, w + 1])
            if b > a and holder is not None:
                ex = executed[holder]
                rows = np.clip(np.searchsorted(ex["t"], g["t"][a:b]), 0, len(ex["t"]) - 1)  # the arm's state at or after
                poses = np.array([kinematics.fk(ex["q"][row]) for row in rows])
                picture.log_grid(name, geometry, g["t"][a:b], poses, g["stroke"][a:b], g["suction"][a:b])
        while k_sparse < len(sparse) and sparse_ids[k_sparse] <= w:
            t, _, kind, item = sparse[k_sparse]
            k_sparse += 1
            if kind == "people":
                picture.log_people(t, *item)
            elif kind == "camera":
                name, frames, k = item
                picture.log_depth_cloud(
                    t,
                    name,
                    frames["color"][k],
                    frames["depth"][k],
                    float(frames["depth_scale"][k]),
                    tuple(frames["intrinsics"][k]),
                    frames["T_world_camera"][k],
                )
            else:
                log_record_event(picture, run_dir, item, kinematics)
    picture.finish()
    return picture


def log_record_event(picture: CellPicture, run_dir: Path, event: dict, kinematics) -> None:
    """One line of the event log: a step's plan when it is ready, every event as text."""
    name = event.get("event", "")
    t = float(event["t"])
    if name == "step_ready":
        planned = load_arrays(Path(run_dir) / f"planned_step{event['index']}.npz")
        if planned is not None:
            picture.log_plan(t, int(event["index"]), str(event.get("skill", "")), *planned_paths(planned, kinematics))
    if name == "step_finished":
        picture.log_coverage(t, int(event["index"]), coverage_from_record(run_dir, int(event["index"])))
    detail = {k: v for k, v in event.items() if k not in ("t", "event")}
    brief = ", ".join(f"{k}={v}" for k, v in detail.items() if isinstance(v, (str, int, float, bool)))
    failed = name in ("run_error", "step_failed", "stop_not_acknowledged") or (
        name in ("run_finished", "step_finished") and detail.get("status") not in (None, "succeeded")
    )
    picture.log_event(t, f"{name}: {brief}"[:500], level="ERROR" if failed else "INFO")
