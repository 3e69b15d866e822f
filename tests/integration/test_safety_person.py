"""Speed and separation monitoring with a scripted person, end to end through real processes:
the arm slows in the reduced zone, is standing still before the person is close, and resumes
once they have left and the reset rules allow."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT
from drapecell.core.safety.ssm import FLOORS

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`


def test_the_arm_slows_stops_and_resumes_around_a_person(tmp_path):
    recipe = (ROOT / "examples" / "recipes" / "demo_person.yaml").read_text()
    recipe = recipe.replace("[[-5.0, 0.4], [-1.5, 0.4]]", "[[-5.0, 0.6], [-0.45, 0.35]]")  # right up to the arm
    path = tmp_path / "person.yaml"
    path.write_text(recipe)
    result = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(path), "--runs-dir", str(tmp_path / "runs")],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next((tmp_path / "runs").iterdir())
    arm = np.load(run_dir / "executed_arm.npz")
    safety = np.load(run_dir / "safety.npz")
    modes = arm["mode"].tolist()
    latest = np.searchsorted(safety["t"], arm["t"], side="right") - 1  # the heartbeat each arm state followed
    valid = latest >= 0
    # the person's stop: the arm stopping while the monitor says stop (a machine pause can add a
    # heartbeat-gap stop of its own at any time; that one is not what this test is about)
    said_stop = np.zeros(len(modes), bool)
    said_stop[valid] = safety["stop"][latest[valid]].astype(bool)
    stops = [i for i, m in enumerate(modes) if m in ("stopping", "protective_stop") and said_stop[i]]
    assert stops, "the monitor stopped the arm for the person"
    first_stop = stops[0]
    # slowed in the reduced zone before stopping
    assert np.min(arm["speed_scale"][:first_stop][np.array(modes[:first_stop]) == "running"]) < 0.9
    assert "protective_stop" in modes[first_stop:]
    # resumed after the person left, and finished where the recipe ends (home)
    stopped = first_stop + modes[first_stop:].index("protective_stop")
    assert "running" in modes[stopped:]
    assert np.allclose(arm["q"][-1], np.radians([0, -90, 90, -90, -90, 0]), atol=2e-3)
    events = [json.loads(line)["event"] for line in (run_dir / "events.jsonl").read_text().splitlines()]
    assert events.index("step_paused") < events.index("step_running") < events.index("step_finished")
    # never moving while the person is within the intrusion and uncertainty buffer
    buffer = FLOORS.intrusion_distance_m + FLOORS.sensor_uncertainty_m + FLOORS.robot_uncertainty_m
    close = safety["min_distance"] < buffer
    assert close.any(), "the scripted person came close (the test would prove nothing otherwise)"
    moving = np.max(np.abs(arm["dq"]), axis=1) > 1e-3
    assert not np.any(moving[valid] & close[latest[valid]])
