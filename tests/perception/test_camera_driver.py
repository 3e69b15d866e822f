"""The sim camera driver as a real process on a real loopback zenoh session: it answers info and
streams decodable, aligned RGB-D frames of its scene — a scripted person included."""

from __future__ import annotations

import json
import threading

import pytest

from conftest import start_process, stop_process
from drapecell.core.cell import Cell
from drapecell.core.messages import CameraInfo, Command, alive_key, decode, decode_rgbd, device_key

pytestmark = pytest.mark.integration


def test_camera_driver_answers_info_and_streams_frames(bus, tmp_path):
    scene = {
        "mould": "dome",
        "camera_eye": [-0.75, -0.05, 2.6],
        "resolution_scale": 0.5,
        "fps": 30.0,
        "robot": None,
        "person": [[0.0, -1.75, 0.0], [100.0, -1.74, 0.0]],
        "person_reach": 0.9,
    }
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    frames, got = [], threading.Event()

    def on_frame(_key, payload):
        frames.append(decode_rgbd(payload))
        if len(frames) >= 3:
            got.set()

    handle = bus.subscribe(device_key("sim", "camera", "top", "rgbd"), on_frame)
    process = start_process(
        [
            "driver",
            "camera",
            "--backend",
            "sim",
            "--name",
            "top",
            "--cell",
            "sim",
            "--option",
            f"scene={tmp_path / 'scene.json'}",
            "--connect",
            bus.listen_endpoints()[0],
        ],
        tmp_path / "camera.log",
    )
    cell = Cell(bus, "sim")
    try:
        cell.wait_alive(
            [alive_key("sim", "camera", "top")], 60.0, lambda: "" if process.poll() is None else (tmp_path / "camera.log").read_text()
        )
        info = decode(CameraInfo, bus.request(device_key("sim", "camera", "top", "info"), Command()))
        assert (info.width, info.height) == (424, 240) and info.depth_scale == 0.001
        assert got.wait(60.0), (tmp_path / "camera.log").read_text()
        seqs = [h.seq for h, _, _ in frames]
        assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
        header, color, depth = frames[-1]
        assert header.intrinsics.fx == pytest.approx(info.intrinsics.fx)
        z = depth[depth > 0] * header.depth_scale
        assert (depth > 0).mean() > 0.9
        # the dome's top (150 mm) is 2.45 m below the camera; the person's head (1.74 m tall,
        # standing on the floor 0.75 m below the table) is 2.6 + 0.75 − 1.74 m from it
        assert depth[119:122, 210:214].mean() * header.depth_scale == pytest.approx(2.45, abs=0.01)
        assert z.min() == pytest.approx(2.6 + 0.75 - 1.74, abs=0.03)
        assert color.reshape(-1, 3).std(axis=0).min() > 5  # a real picture, not a blank
    finally:
        stop_process(process)
        handle.close()
        cell.close()
    assert process.returncode in (0, -15), (tmp_path / "camera.log").read_text()
