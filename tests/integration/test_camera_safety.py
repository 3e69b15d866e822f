"""Depth-camera person detection in the loop, all real processes: a scripted person walks up to
the arm, seen by the sim camera (rendered live) or by the live RealSense backend (a synthesised
recording streamed through pyrealsense2's playback device); the person detector finds them in
the depth frames (not the arm, which the camera also sees) and the safety monitor stops the cell."""

from __future__ import annotations

import json
import subprocess
import sys
import threading

import pytest

import numpy as np

from conftest import StateWatch, reset_once_clear, start_process, start_sim_arm, stop_process
from drapecell.core.cell import Cell
from drapecell.core.messages import CameraInfo, Command, SafetyState, alive_key, decode, decode_rgbd, device_key, safety_state_key

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`


class SafetyWatch:
    """The monitor's verdicts as the test's session hears them; waits go forward in the stream."""

    def __init__(self, bus, log) -> None:
        self.states: list[SafetyState] = []
        self.log = log  # shown when a wait times out
        self._changed = threading.Condition()
        bus.subscribe(safety_state_key("sim"), self._on)

    def _on(self, _k, payload) -> None:
        with self._changed:
            self.states.append(decode(SafetyState, payload))
            self._changed.notify_all()

    def wait(self, predicate, what: str, after: int = -1, timeout_s: float = 60.0) -> int:
        """The index of the first verdict after index ``after`` that satisfies ``predicate``."""

        def found() -> int | None:
            return next((k for k in range(after + 1, len(self.states)) if predicate(self.states[k])), None)

        with self._changed:
            ok = self._changed.wait_for(lambda: found() is not None, timeout=timeout_s)
            last = self.states[-1] if self.states else None
            assert ok, f"no {what}; last: {last}\n{self.log.read_text() if self.log.exists() else ''}"
            return found()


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
    safety = SafetyWatch(bus, tmp_path / "monitor.log")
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

        # while the camera learns the empty cell the monitor holds the cell stopped (a silent source)
        k = safety.wait(lambda s: s.stop and "silent" in s.reason, "stop while the camera source is not yet working")
        # then the cell is clear: the arm in view is not mistaken for a person
        k = safety.wait(lambda s: not s.stop and s.zone == "clear" and s.min_distance is None, "a clear verdict", k)
        # the person walks up: seen, and the cell is stopped with the person still a safe distance away
        k = safety.wait(lambda s: s.min_distance is not None, "the person seen", k)
        k = safety.wait(lambda s: s.zone == "protective" and s.stop and s.min_distance is not None, "a protective stop", k - 1)
        first_stop = safety.states[k]
        assert first_stop.min_distance > 0.3, first_stop
    finally:
        cell.close()
        for process in (monitor, detector, arm, camera):
            stop_process(process)


def test_a_person_in_a_recording_streamed_by_the_realsense_backend_stops_the_moving_arm(bus, tmp_path):
    """The realsense camera driver, in its own process, plays a recording of the cell (the arm at
    rest, a person standing outside it, then walking up to the arm) in real time; the sim arm is
    moving a slow trajectory by then. The detector sees the person in the played depth frames,
    the monitor slows the arm in the reduced zone and stops it in the protective one, and the
    arm latches a protective stop for the person and stands still."""
    from drapecell.core.motion.joint_moves import rest_to_rest
    from drapecell.core.perception.cell_scene import CellScene
    from drapecell.core.perception.rs_synth import synthesise_recording
    from drapecell.core.robot import HOME_JOINTS_RAD, load_robot
    from drapecell.core.skill import Control, Status

    scene = CellScene(
        mould="tray",
        camera_eye=(-1.2, 1.6, 1.6),
        camera_target=(-0.9, 0.0, -0.3),
        resolution_scale=0.5,  # 424 × 240, a D455 mode
        fps=15.0,
        robot="ur10",
        # outside the cell (4 m from the base) for 6 s, then up to the arm by 10 s
        person=[[0.0, -4.0, -1.6], [6.0, -4.0, -1.6], [10.0, -0.9, -0.7], [60.0, -0.9, -0.7]],
    )
    recording = synthesise_recording(scene, tmp_path / "walk.db3", 13.0, HOME_JOINTS_RAD)
    (tmp_path / "monitor.json").write_text(json.dumps({"cell": "sim", "person_sources": ["camera:top"]}))
    endpoint = bus.listen_endpoints()[0]
    safety = SafetyWatch(bus, tmp_path / "camera.log")
    headers = []

    def on_frame(_k, payload):
        if len(headers) < 5:
            headers.append(decode_rgbd(payload)[0])

    bus.subscribe(device_key("sim", "camera", "top", "rgbd"), on_frame)
    arm = start_sim_arm(bus, tmp_path / "arm.log")
    watch = StateWatch(bus, "sim", "arm")
    monitor = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.safety.monitor", "--config", str(tmp_path / "monitor.json"), "--connect", endpoint],
        stdout=open(tmp_path / "monitor.log", "w"),
        stderr=subprocess.STDOUT,
    )
    detector = start_process(["person-detector", "--camera", "top", "--connect", endpoint], tmp_path / "detector.log")
    cell = Cell(bus, "sim")
    camera = None
    control, outcome = Control(), {}
    runner = None
    try:
        cell.wait_alive([alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 60.0)
        robot = load_robot("ur10")
        start = np.asarray(watch.latest().q)
        traj = rest_to_rest(start, start + np.array([0.9, 0.0, 0.0, 0.0, 0.0, 0.0]), robot.limits.scaled(0.03), 0.002)  # 35 s
        camera = start_process(
            ["driver", "camera", "--backend", "realsense", "--name", "top", "--connect", endpoint]
            + ["--option", f"playback={recording.path}", "--option", f"pose={recording.pose}"]
            + ["--option", f"width={recording.width}", "--option", f"height={recording.height}", "--option", f"fps={recording.fps}"],
            tmp_path / "camera.log",
        )
        cell.wait_alive(
            [alive_key("sim", "camera", "top")], 60.0, lambda: "" if camera.poll() is None else (tmp_path / "camera.log").read_text()
        )
        info = decode(CameraInfo, bus.request(device_key("sim", "camera", "top", "info"), Command()))
        assert info.serial == recording.serial and "played back from walk.db3" in info.model, info

        # until the detector has learnt the empty cell from the first played frames: stopped
        k = safety.wait(lambda s: s.stop and "silent" in s.reason, "stop while the camera source is not yet working")
        k = safety.wait(lambda s: not s.stop and s.zone == "clear" and s.min_distance is None, "a clear verdict", k)
        reset_once_clear(cell.cobot("arm"), watch)  # the start-up stop latched the arm
        runner = threading.Thread(target=lambda: outcome.setdefault("outcome", cell.cobot("arm").execute(traj, control)), daemon=True)
        runner.start()
        watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.01, timeout_s=20.0, what="the arm moving")
        assert not any(s.min_distance is not None for s in safety.states[k:]), "the person was near before the arm moved"
        # the person walks up: slowed, then stopped a safe distance away
        k = safety.wait(lambda s: s.zone == "reduced" and 0.0 < s.speed_scale < 1.0, "a reduced-speed verdict", k)
        k = safety.wait(lambda s: s.zone == "protective" and s.stop and s.min_distance is not None, "a protective stop for the person", k)
        first_stop = safety.states[k]
        assert first_stop.min_distance > 0.3, first_stop
        held = watch.wait(
            lambda s: s.mode == "protective_stop" and "person at" in s.reason, timeout_s=20.0, what="the arm latched for the person"
        )
        assert held.speed_scale < 1e-9 and np.allclose(held.dq, 0.0, atol=1e-4), held
        slowed = [s for s in watch.states if s.mode == "running" and 0.0 < s.speed_scale < 1.0]
        assert slowed, "the arm never ran at a reduced speed scale"
        assert np.abs(np.asarray(held.q) - traj.q[-1]).max() > 0.1, "the arm finished its move before the person came"
        assert headers and all(h.frame_number is not None and h.t_capture is None for h in headers)
        # the recording plays once: at its end the camera driver says so and ends, and the monitor
        # stops the cell for the silent detection
        assert camera.wait(timeout=60) == 0, (tmp_path / "camera.log").read_text()
        ended = next(line for line in (tmp_path / "camera.log").read_text().splitlines() if "ended after" in line)
        assert f"the recording {recording.path} ended after" in ended
        safety.wait(lambda s: s.stop and "silent" in s.reason, "a stop once the recording ended", k)
        print(
            f"\nplayback {recording.path.name} ({recording.frames} frames, {recording.width}x{recording.height} @ {recording.fps}):"
            f" reduced to {min(s.speed_scale for s in slowed):.2f}, stopped with the person {first_stop.min_distance:.2f} m away\n{ended}"
        )
    finally:
        control.abort("test over")
        if runner is not None:
            runner.join(timeout=20)
        cell.close()
        watch.close()
        for process in (monitor, detector, arm, camera):
            if process is not None:
                stop_process(process)
    assert outcome["outcome"].status is not Status.SUCCEEDED
