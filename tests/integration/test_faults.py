"""Fault tests: kill -9 and SIGSTOP of the arm's driver and of the safety monitor mid-motion.

For each: how long until the moving arm is stopping (the monitor's faults) or the run has noticed
(the driver's own faults: its device stops with it), that the run aborts with the reason, and
that the arm did not keep executing its trajectory after the stop began.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

pytestmark = pytest.mark.integration

RECIPE = (ROOT / "examples" / "recipes" / "demo_move.yaml").read_text().replace(
    "params: {through: [over_mould_left], speed_fraction: 0.6}",
    "params: {through: [over_mould_left, over_mould_right, over_mould_left, over_mould_right], speed_fraction: 0.5}")


def start(tmp_path: Path) -> subprocess.Popen:
    path = tmp_path / "long.yaml"
    path.write_text(RECIPE)
    return subprocess.Popen([sys.executable, "-m", "drapecell.core.cli", "run", str(path), "--runs-dir",
                             str(tmp_path / "runs")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})


def read_until(process: subprocess.Popen, text: str) -> list[str]:
    lines = []
    for line in process.stdout:
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError("".join(lines))


@pytest.mark.parametrize("target", ["monitor", "driver"])
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "sigstop"])
def test_fault_mid_motion_stops_the_arm_and_aborts_the_run(tmp_path, target, how):
    process = start(tmp_path)
    lines = read_until(process, "step 0 (move): moving")
    run_dir = Path(next(l for l in lines if "recording to" in l).split("recording to", 1)[1].strip())
    events = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    pid = next(e["pid"] for e in events if e["event"] == ("safety_started" if target == "monitor" else "driver_started"))
    time.sleep(0.5)  # let the arm get up to speed: this is the scenario, not synchronisation
    hit_at = time.time()
    os.kill(pid, how)
    try:
        output, _ = process.communicate(timeout=90)
    finally:
        if how == signal.SIGSTOP:
            os.kill(pid, signal.SIGCONT) if _alive(pid) else None
    assert process.returncode == 1, output
    log = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    finished = log[-1]
    assert finished["event"] == "run_finished" and finished["status"] == "failed"
    assert "vanished" in finished["reason"] or "heartbeat missing" in finished["reason"], finished["reason"]
    noticed_s = next(e["t"] for e in log if e["event"] == "step_finished") - hit_at
    arm = np.load(run_dir / "executed_arm.npz")
    after = arm["t"] > hit_at
    if target == "monitor":
        modes = arm["mode"][after].tolist()
        assert "stopping" in modes or "protective_stop" in modes
        first = int(np.argmax(np.isin(arm["mode"], ["stopping", "protective_stop"]) & after))
        stopping_s = arm["t"][first] - hit_at
        rate = arm["speed_scale"][first:]
        # the trajectory did not go on after the stop began: the rate at which the arm moves along
        # it (the applied speed scale) only ramps down, to zero, and the arm ends at rest
        assert np.all(np.diff(rate) <= 1e-9), "the arm sped up along its trajectory after the stop began"
        assert rate[-1] == 0.0 and np.linalg.norm(arm["dq"][-1]) < 1e-3
        print(f"\n{target} {how.name}: arm stopping {stopping_s * 1000:.0f} ms after the fault, run noticed after {noticed_s:.2f} s")
        assert stopping_s < 0.5
    else:
        # the arm is the driver's own device: with the driver gone its states end; the run noticed
        assert np.all(arm["t"] <= hit_at + 0.05) or how == signal.SIGSTOP
        print(f"\n{target} {how.name}: run noticed after {noticed_s:.2f} s")
    assert noticed_s < 5.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


@pytest.mark.parametrize("recipe_name,kind", [("edge_panel_0_90.yaml", "grid"), ("demo_camera_person.yaml", "camera")])
def test_kill_9_of_another_device_stops_the_moving_arm_and_the_run(tmp_path, recipe_name, kind):
    """The grid tool or the person-detecting camera dies while the arm moves: the arm is stopping
    within a fraction of a second (the runtime stops it; for the camera the monitor does too)."""
    process = subprocess.Popen([sys.executable, "-m", "drapecell.core.cli", "run", str(ROOT / "examples" / "recipes" / recipe_name),
                                "--runs-dir", str(tmp_path / "runs")], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    lines = read_until(process, "): moving")
    run_dir = Path(next(l for l in lines if "recording to" in l).split("recording to", 1)[1].strip())
    events = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    pid = next(e["pid"] for e in events if e["event"] == "driver_started" and e["kind"] == kind)
    time.sleep(0.3)  # into the motion: the scenario, not synchronisation
    hit_at = time.time()
    os.kill(pid, signal.SIGKILL)
    output, _ = process.communicate(timeout=90)
    assert process.returncode == 1, output
    finished = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()][-1]
    assert finished["status"] == "failed" and "vanished" in finished["reason"], finished
    arm = np.load(run_dir / "executed_arm.npz")
    after = arm["t"] > hit_at
    stop = np.isin(arm["mode"], ["stopping", "protective_stop"]) & after
    assert stop.any(), "the arm was not stopped"
    first = int(np.argmax(stop))
    print(f"\n{kind} kill -9: arm stopping {(arm['t'][first] - hit_at) * 1000:.0f} ms after the fault")
    assert arm["t"][first] - hit_at < 0.5
    assert np.all(np.diff(arm["speed_scale"][first:]) <= 1e-9) and arm["speed_scale"][-1] == 0.0
