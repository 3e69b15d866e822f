"""The 0/90 edge-panel wave drape (12 × 10 cups) with its grid on ``grid/modbus``, against the
simulated grid controller (``drivers/grid/modbus_plc.py``: pymodbus's own Modbus TCP server, the
sim grid's physics behind it) in a process of its own; the baseline, in the same run, is the same
planned grid trajectories fed to the sim grid's physics every control period (an ideal link).

Prints the recipe run's outcome and wall time, what the controller saw of the setpoint stream —
frames applied, control periods it interpolated (frames the driver replaced because the link was
slower than the control rate), the largest FRAME step — and the following error, the largest
|target − actual stroke| over the 120 actuators as each control period of a moving reference
began, p50 / p99 / max, for the Modbus run and the ideal link, and their ratio. The controller
faults at 10 mm (the sim grid's threshold).

The simulated controller stands in for a PLC with a CPU of its own; on a loaded shared machine
its requests still wait for the CPU, hence the wider link timeouts (``--link-timeout-s``).
Run: .venv/bin/python bench/bench_grid_modbus.py [--rate-hz 250] [--frame-hz 62.5]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "examples" / "recipes" / "edge_panel_0_90.yaml"
GRID_ENTRY = "- {kind: grid, name: grid, backend: sim}"


def recipe_on(backend_entry: str, folder: Path, name: str) -> Path:
    text = RECIPE.read_text()
    assert GRID_ENTRY in text, f"{RECIPE} no longer has the line {GRID_ENTRY!r}"
    text = text.replace(GRID_ENTRY, backend_entry).replace("../moulds/", f"{RECIPE.parent.parent / 'moulds'}/")
    path = folder / name
    path.write_text(text)
    return path


def ideal_link_errors(rate_hz: float) -> np.ndarray:
    """The planned grid trajectories, as the grid node samples them (path clock at full speed),
    fed to the sim grid's physics every control period: its following error per moving period [m]."""
    from drapecell.core.cell_grid import grid_message
    from drapecell.core.motion.time_scaling import sample_at
    from drapecell.core.planning import initial_joints, plan_steps
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for
    from drapecell.drivers.grid import acceptance
    from drapecell.drivers.grid.sim import SimGrid

    host = plugin_host_for(RECIPE)
    recipe = load_recipe(RECIPE, host=host)
    plans = plan_steps(recipe, {"arm": initial_joints(recipe)}, host)
    errors: list[float] = []
    grid = None
    for plan in plans:
        design = getattr(plan, "design", None)
        if design is None:
            continue
        model, limits = design.model, design.model.limits()
        grid = grid or SimGrid(model, 1.0 / rate_hz, float(design.grid[0].stroke[0][0]))
        grid.s = np.asarray(design.grid[0].stroke[0], dtype=float).copy()
        for motion in design.grid:
            message = grid_message(
                "ideal", model.rows, model.cols, motion.dt, motion.stroke, motion.suction,
                limits.max_velocity, limits.max_acceleration, limits.max_jerk,
            )  # fmt: skip
            reason, traj = acceptance.check(message, model, grid.s.copy(), grid.ds.copy())
            assert not reason, reason
            for t in np.arange(1, int(round(traj.duration * rate_hz)) + 1) / rate_hz:
                s, ds, dds = sample_at(traj.dt, traj.stroke, traj.velocity, traj.acceleration, min(t, traj.duration))
                if np.any(ds != 0.0):
                    errors.append(float(np.max(np.abs(s - grid.s))))
                grid.servo(s, ds, dds)
            assert not grid.fault, grid.fault
    return np.asarray(errors)


def wait_port(port: int, process: subprocess.Popen, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise SystemExit(f"the simulated controller exited ({process.returncode})")
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.05)  # polling a port that is not open yet: nothing to wait on
    raise SystemExit(f"the simulated controller did not open port {port}")


def figures(errors_m) -> dict:
    e = np.asarray(errors_m)
    return {"p50": np.percentile(e, 50), "p99": np.percentile(e, 99), "max": e.max(), "periods": e.size}


def main() -> None:
    from drapecell.core.limits import GRID_CONTROL_RATE_HZ

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rate-hz", type=float, default=GRID_CONTROL_RATE_HZ, help="the Modbus backend's control (frame) rate")
    parser.add_argument("--frame-hz", type=float, default=None, help="the backend's frame_hz (default: one frame a control period)")
    parser.add_argument("--link-timeout-s", type=float, default=1.0, help="the backend's timeout_s and watchdog_s (a cell's: 0.1 / 0.2 s)")
    args = parser.parse_args()
    from drapecell.core.bus import free_port
    from drapecell.core.runtime import Runtime

    ideal = figures(ideal_link_errors(args.rate_hz))
    with tempfile.TemporaryDirectory(prefix="bench-grid-modbus-") as tmp:
        folder = Path(tmp)
        port = free_port()
        options = (
            f"host: 127.0.0.1, port: {port}, timeout_s: {args.link_timeout_s}, watchdog_s: {args.link_timeout_s}, rate_hz: {args.rate_hz}"
        )
        options += f", frame_hz: {args.frame_hz}" if args.frame_hz else ""
        entry = f"- {{kind: grid, name: grid, backend: modbus, options: {{{options}}}}}"
        stats_file = folder / "stats.json"
        controller = subprocess.Popen(
            [sys.executable, "-m", "drapecell.drivers.grid.modbus_plc", "--port", str(port), "--rows", "10", "--cols", "12"]
            + ["--stats", str(stats_file)],
            stdout=subprocess.DEVNULL,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        try:
            wait_port(port, controller)
            started = time.monotonic()
            outcome = Runtime(recipe_on(entry, folder, "modbus.yaml"), runs_dir=folder / "runs", say=lambda *a: None).run()
            wall = time.monotonic() - started
        finally:
            controller.terminate()
            controller.wait(10)
        stats = json.loads(stats_file.read_text())
    tool_faults = [f["fault"] for f in stats["faults"] if "watchdog" not in f["fault"]]
    trips = [f["fault"] for f in stats["faults"] if "watchdog" in f["fault"]]
    print(
        f"edge-panel 0/90 wave drape, grid on modbus at {args.rate_hz:g} Hz, frames at {args.frame_hz or args.rate_hz:g} Hz: {outcome.status} in {wall:.1f} s (planning included) {outcome.reason}"
    )
    print(
        f"  controller: {stats['frames_applied']} frames applied, {stats['periods_filled']} periods interpolated "
        f"(largest FRAME step {stats['largest_step']}); tool faults: {'; '.join(tool_faults) or 'none'}; "
        f"watchdog trips: {len(trips)} (the driver's end trips it once)"
    )
    modbus = stats["following_error_m"]
    if not modbus["periods"]:
        print("  following error: the grid never moved over Modbus")
        return
    for label, f in (("modbus link", modbus), ("ideal link (baseline)", ideal)):
        print(
            f"  following error, {label}: p50 {f['p50'] * 1e3:.3f} mm, p99 {f['p99'] * 1e3:.3f} mm, max {f['max'] * 1e3:.3f} mm "
            f"over {f['periods']} moving periods"
        )
    print(f"  ratio modbus / ideal: p99 {modbus['p99'] / ideal['p99']:.2f}, max {modbus['max'] / ideal['max']:.2f}")


if __name__ == "__main__":
    main()
