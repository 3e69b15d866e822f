"""`drapecell run` end to end: the sim cell is started, the arm really moves, the record is
complete — also when the run is interrupted or a driver dies under it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT

pytestmark = pytest.mark.integration

DEMO = ROOT / "examples" / "recipes" / "demo_move.yaml"


def run_cli(*args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drapecell.core.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def only_run_dir(runs: Path) -> Path:
    dirs = [d for d in runs.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


def test_demo_recipe_runs_and_leaves_a_complete_record(tmp_path):
    result = run_cli("run", str(DEMO), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run succeeded" in result.stdout
    run_dir = only_run_dir(tmp_path / "runs")
    assert f"run record: {run_dir}" in result.stdout.replace("\n", "")
    for name in (
        "recipe.yaml",
        "recipe.sha256",
        "plugins.json",
        "events.jsonl",
        "summary.json",
        "executed_arm.npz",
        "joints_arm.png",
        "planned_step0.npz",
    ):
        assert (run_dir / name).is_file(), name
    assert (run_dir / "recipe.yaml").read_text() == DEMO.read_text()
    kinds = [e["event"] for e in events(run_dir)]
    assert kinds[0] == "run_created" and kinds[-1] == "run_finished"
    assert kinds.count("step_finished") == 3
    executed = np.load(run_dir / "executed_arm.npz")
    # the arm really moved, and ended where the last step (home) put it
    assert np.ptp(executed["q"][:, 0]) > 0.3
    assert np.allclose(executed["q"][-1], np.radians([0, -90, 90, -90, -90, 0]), atol=2e-3)
    plugins = json.loads((run_dir / "plugins.json").read_text())
    assert {"skill_move", "driver_cobot_sim"} <= {p["name"] for p in plugins}
    assert all(p["version"] for p in plugins)


def _start_run(tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(DEMO), "--runs-dir", str(tmp_path / "runs")],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _wait_for_line(process: subprocess.Popen, text: str) -> list[str]:
    """Read the run's output line by line (blocking) until a line contains ``text``."""
    seen = []
    for line in process.stdout:
        seen.append(line)
        if text in line:
            return seen
    raise AssertionError(f"the run ended without printing {text!r}: {''.join(seen)}")


def _run_dir(lines: list[str]) -> Path:
    line = next(l for l in lines if "recording to" in l)
    return Path(line.split("recording to", 1)[1].strip())


def test_ctrl_c_stops_the_arm_and_closes_the_record(tmp_path):
    process = _start_run(tmp_path)
    lines = _wait_for_line(process, "step 0 (move): moving")
    run_dir = _run_dir(lines)
    process.send_signal(signal.SIGINT)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 130, output
    assert "interrupted (Ctrl-C)" in output
    log = events(run_dir)
    assert log[-1]["event"] == "run_finished" and log[-1]["status"] == "aborted"
    finished = [e for e in log if e["event"] == "step_finished"]
    assert finished and finished[0]["status"] == "aborted"
    executed = np.load(run_dir / "executed_arm.npz")
    assert np.allclose(executed["dq"][-1], 0.0, atol=1e-3), "the arm was left standing"
    assert "protective_stop" in set(executed["mode"].tolist()) or "stopping" in set(executed["mode"].tolist())


@pytest.mark.slow
def test_a_driver_killed_mid_run_aborts_the_run_with_the_reason(tmp_path):
    process = _start_run(tmp_path)
    lines = _wait_for_line(process, "step 1 (move): moving")
    run_dir = _run_dir(lines)
    pid_line = next(e["pid"] for e in events(run_dir) if e["event"] == "driver_started")
    os.kill(pid_line, signal.SIGKILL)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1, output
    log = events(run_dir)
    assert log[-1]["event"] == "run_finished" and log[-1]["status"] == "failed"
    assert "cobot/arm vanished" in log[-1]["reason"] or "fell silent" in log[-1]["reason"], log[-1]["reason"]


def test_sigusr1_pauses_the_step_on_its_path_and_sigusr2_resumes_it(tmp_path):
    process = _start_run(tmp_path)
    lines = _wait_for_line(process, "step 1 (move): moving")
    process.send_signal(signal.SIGUSR1)
    lines += _wait_for_line(process, "step 1 (move): paused")
    process.send_signal(signal.SIGUSR2)
    lines += _wait_for_line(process, "step 1 (move): running")
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0, "".join(lines) + output
    run_dir = _run_dir(lines)
    kinds = [e["event"] for e in events(run_dir)]
    assert kinds.index("step_paused") < kinds.index("step_running")
    executed = np.load(run_dir / "executed_arm.npz")
    assert "paused" in set(executed["mode"].tolist())


@pytest.mark.slow
def test_a_faster_than_real_time_sim_runs_the_same_motion(tmp_path):
    recipe = tmp_path / "fast.yaml"
    recipe.write_text(
        DEMO.read_text().replace(
            "  initial_joints_deg: [0, -90, 90, -90, -90, 0]\n", "  initial_joints_deg: [0, -90, 90, -90, -90, 0]\n  sim_speed: 5\n"
        )
    )
    result = run_cli("run", str(recipe), "--runs-dir", str(tmp_path / "runs"), cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = only_run_dir(tmp_path / "runs")
    executed = np.load(run_dir / "executed_arm.npz")
    planned = np.load(run_dir / "planned_step1.npz")
    moving = executed["trajectory_id"] != ""
    # five control cycles per state message period: about a fifth of the state messages of a 1× run
    planned_s = sum(float(np.load(run_dir / f"planned_step{i}.npz")["q0"].shape[0]) * 0.002 for i in range(3))
    assert moving.sum() < planned_s / 0.008 / 5 * 1.5
    assert np.allclose(executed["q"][-1], np.radians([0, -90, 90, -90, -90, 0]), atol=2e-3)
    assert planned["q0"].shape[0] > 100


def test_sigterm_while_planning_ends_the_run_at_once(tmp_path):
    """The dome's plan takes minutes; a stop then must not wait for it (nothing moves yet)."""
    import time

    recipe = ROOT / "examples" / "recipes" / "dome_auto_drape.yaml"
    process = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(recipe), "--runs-dir", str(tmp_path / "runs")],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines = _wait_for_line(process, "planning 1 step(s)")
    run_dir = _run_dir(lines)
    process.send_signal(signal.SIGTERM)
    sent = time.monotonic()
    try:
        output, _ = process.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        process.kill()
        process.communicate()
        raise AssertionError("planning went on after SIGTERM")
    assert time.monotonic() - sent < 30, "planning went on after SIGTERM"
    assert process.returncode == 1, "".join(lines) + output
    log = events(run_dir)
    assert log[-1]["event"] == "run_finished" and log[-1]["status"] == "aborted"
    assert "planning terminated (SIGTERM)" in log[-1]["reason"]
    assert "Traceback" not in output
