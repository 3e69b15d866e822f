"""Depth-camera person detection in the loop, all real processes: the sim camera renders a
scripted person walking up to the arm; the person detector finds them in the depth frames (not
the arm, which the camera also sees) and the safety monitor stops the cell."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

from conftest import start_process, stop_process
from drapecell.core.cell import Cell
from drapecell.core.messages import SafetyState, alive_key, decode, safety_state_key

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`


def test_a_person_seen_by_the_depth_camera_stops_the_cell(bus, tmp_path):
    scene = {
        "mould": "tray",
        "camera_eye": [-1.2, 1.6, 1.6],
        "camera_target": [-0.9, 0.0, -0.3],
        "resolution_scale": 0.5,
        "fps": 15.0,
        "robot": "ur10",
        "person": [[0.0, -4.0, -1.6], [5.0, -4.0, -1.6], [9.0, -0.9, -0.7], [30.0, -0.9, -0.7]],
    }
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    (tmp_path / "monitor.json").write_text(json.dumps({"cell": "sim", "person_sources": ["camera:top"]}))
    endpoint = bus.listen_endpoints()[0]
    states: list[SafetyState] = []
    changed = threading.Condition()

    def on_safety(_k, payload):
        with changed:
            states.append(decode(SafetyState, payload))
            changed.notify_all()

    bus.subscribe(safety_state_key("sim"), on_safety)
    camera = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "drapecell.core.cli",
            "driver",
            "camera",
            "--name",
            "top",
            "--option",
            f"scene={tmp_path / 'scene.json'}",
            "--connect",
            endpoint,
        ],
        stdout=open(tmp_path / "camera.log", "w"),
        stderr=subprocess.STDOUT,
    )
    arm = start_process(["driver", "cobot", "--name", "arm", "--connect", endpoint], tmp_path / "arm.log")
    monitor = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.safety.monitor", "--config", str(tmp_path / "monitor.json"), "--connect", endpoint],
        stdout=open(tmp_path / "monitor.log", "w"),
        stderr=subprocess.STDOUT,
    )
    detector = start_process(["person-detector", "--camera", "top", "--connect", endpoint], tmp_path / "detector.log")
    cell = Cell(bus, "sim")
    try:
        cell.wait_alive([alive_key("sim", "camera", "top"), alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 60.0)

        def wait_for(predicate, what, timeout_s=60.0):
            with changed:
                ok = changed.wait_for(lambda: any(predicate(s) for s in states), timeout=timeout_s)
            assert ok, f"no {what}; last: {states[-1] if states else None}\n{(tmp_path / 'monitor.log').read_text()}"

        # while the camera learns the empty cell the monitor holds the cell stopped (a silent source)
        wait_for(lambda s: s.stop and "silent" in s.reason, "stop while the camera source is not yet working")
        # then the cell is clear: the arm in view is not mistaken for a person
        wait_for(lambda s: not s.stop and s.zone == "clear" and s.min_distance is None, "a clear verdict")
        # the person walks up: seen, and the cell is stopped with the person still a safe distance away
        wait_for(lambda s: s.min_distance is not None, "the person seen")
        wait_for(lambda s: s.zone == "protective" and s.stop and s.min_distance is not None, "a protective stop")
        first_stop = next(s for s in states if s.zone == "protective" and s.min_distance is not None)
        assert first_stop.min_distance > 0.3, first_stop
    finally:
        cell.close()
        for process in (monitor, detector, arm, camera):
            stop_process(process)
