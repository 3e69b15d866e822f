"""The realsense backend streaming a recording through pyrealsense2's own playback device, and
the synthesised rehearsal recordings it plays: written by ``rs.recorder`` around a software
device, read back by the SDK, bit-exact and at the recorded pace."""

from __future__ import annotations

import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from hypothesis import given, strategies as st
from pydantic import ValidationError

from drapecell.core.errors import DrapecellError
from drapecell.core.learning.recordings import parse_pose
from drapecell.core.perception.cell_scene import CellScene
from drapecell.core.perception.realsense import RecordingError, load_playback_device, open_recording
from drapecell.core.perception.rs_synth import pose_option, render_frames, synthesise_recording
from drapecell.drivers.camera.realsense import RealSenseCamera, RealSenseOptions

HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
# small and short: 212 × 120 at 15 fps for 1.6 s, a person crossing the view
SCENE = CellScene(
    camera_eye=(-1.2, 1.6, 1.6),
    camera_target=(-0.9, 0.0, -0.3),
    resolution_scale=0.25,
    fps=15.0,
    person=[[0.0, -2.5, -1.6], [1.6, -1.0, -0.8]],
)
SECONDS = 1.6


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return synthesise_recording(SCENE, tmp_path_factory.mktemp("rec") / "walk.db3", SECONDS, HOME)


def play(path, width: int, height: int, fps: int, on_end=None) -> RealSenseCamera:
    settings = RealSenseOptions(pose="0,0,1,180,0,0", width=width, height=height, fps=fps, playback=path)
    return RealSenseCamera(load_playback_device(path), settings, "top", parse_pose(settings.pose), on_end)


def test_the_synthesised_recording_is_an_sdk_recording_of_the_scene(recording):
    assert (recording.frames, recording.fps, recording.width, recording.height) == (24, 15, 212, 120)
    assert not list(recording.path.parent.glob(".*partial*")), "no half-written file left beside it"
    with open_recording(recording.path) as rec:
        assert recording.serial in rec.info.device and "synthesised" in rec.info.device
        renderer = SCENE.renderer()
        for got, want in ((rec.info.depth.intrinsics, renderer.depth_intrinsics), (rec.info.color.intrinsics, renderer.color_intrinsics)):
            assert got.as_dict() == pytest.approx(want.as_dict(), rel=1e-6)  # the SDK keeps float32
        assert np.allclose(rec.info.T_depth_color, renderer.T_depth_color, atol=1e-6)
        assert rec.info.depth_scale == pytest.approx(renderer.depth_scale)
        assert rec.info.duration_s == pytest.approx(SECONDS, abs=0.3)  # written in real time
        played = [f.depth for f in rec.frames()]
    rendered = [d for d, _ in render_frames(SCENE, recording.frames, HOME)]  # seeded: the same frames again
    assert len(played) >= recording.frames - 1
    offset = next(k for k, d in enumerate(rendered) if np.array_equal(d, played[0]))
    assert all(np.array_equal(p, r) for p, r in zip(played, rendered[offset:]))
    # the person walks: the frames differ where they are
    assert not np.array_equal(rendered[0], rendered[-1])


def test_the_backend_streams_the_recording_at_its_pace_and_says_when_it_ended(recording, capfd):
    end = threading.Event()
    camera = play(recording.path, recording.width, recording.height, recording.fps, on_end=end.set)
    got, arrived = [], []
    try:
        info = camera.info()
        assert info.serial == recording.serial and f"played back from {recording.path.name}" in info.model
        assert (info.width, info.height, info.fps) == (recording.width, recording.height, recording.fps)
        deadline = time.monotonic() + 30.0
        while not end.is_set() and time.monotonic() < deadline:
            frame = camera.capture(0.0)
            if frame is not None:
                got.append(frame)
                arrived.append(time.monotonic())
    finally:
        camera.close()
    assert end.is_set() and camera.ended, "the end of the recording was not noticed"
    assert len(got) >= recording.frames - 2, f"{len(got)} of {recording.frames} frames"
    numbers = [f[2]["frame_number"] for f in got]
    assert numbers == sorted(set(numbers))
    assert all(f[2]["t_capture"] is None for f in got), "a recording's clock is not this machine's"
    assert got[-1][2]["dropped"] == numbers[-1] - numbers[0] + 1 - len(got)
    # real time: the frames come at the recorded pace, not as fast as they decode (a loaded
    # machine can only stretch this, never shorten it)
    assert arrived[-1] - arrived[0] >= 0.7 * (numbers[-1] - numbers[0]) / recording.fps
    rendered = render_frames(SCENE, recording.frames, HOME)
    assert all(np.array_equal(depth, rendered[n][0]) for _, depth, f in got for n in [f["frame_number"]])
    err = capfd.readouterr().err
    assert f"the recording {recording.path} ended after {len(got)} frames" in err and "the camera driver ends" in err
    assert "no frame from RealSense" not in err, "the end is not reported as a stall"


def test_a_mode_the_recording_lacks_names_the_modes_it_has(recording):
    with pytest.raises(DrapecellError, match=r"no depth z16 mode at 848x480 @ 30 fps; its modes: .*212x120 z16 @ 15"):
        play(recording.path, 848, 480, 30)


def test_playback_goes_with_neither_record_nor_serial(tmp_path):
    with pytest.raises(ValidationError, match="playback and record together"):
        RealSenseOptions(pose="0,0,1,0,0,0", playback=tmp_path / "a.db3", record=tmp_path / "b.db3")
    with pytest.raises(ValidationError, match="playback and serial together"):
        RealSenseOptions(pose="0,0,1,0,0,0", playback=tmp_path / "a.db3", serial="123")


def test_a_missing_or_foreign_recording_is_one_line_and_exit_2(tmp_path):
    (tmp_path / "notes.db3").write_text("not a recording")
    for path, message in (
        (tmp_path / "gone.db3", f"{tmp_path / 'gone.db3'}: no such file"),
        (tmp_path / "notes.db3", f"{tmp_path / 'notes.db3'}: not a RealSense recording"),
    ):
        result = subprocess.run(
            [sys.executable, "-m", "drapecell.core.cli", "driver", "camera", "--backend", "realsense", "--name", "top"]
            + ["--option", "pose=0,0,1,180,0,0", "--option", f"playback={path}"],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == 2, result.stderr
        assert message in result.stderr and "Traceback" not in result.stderr, result.stderr


def test_synthesis_refuses_what_a_realsense_cannot_record(tmp_path):
    with pytest.raises(DrapecellError, match="whole number of frames per second"):
        synthesise_recording(CellScene(fps=12.5, resolution_scale=0.25), tmp_path / "a.db3", 1.0)
    with pytest.raises(DrapecellError, match="written as .db3"):
        synthesise_recording(SCENE, tmp_path / "a.bag", 1.0)
    with pytest.raises(RecordingError, match="no such file"):
        load_playback_device(tmp_path / "a.db3")
    assert not list(tmp_path.iterdir())


@given(
    st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3),
    st.floats(-179.0, 179.0),
    st.floats(-89.0, 89.0),
    st.floats(-179.0, 179.0),
)
def test_the_pose_option_reads_back_as_the_pose(xyz, roll, pitch, yaw):
    T = parse_pose(",".join(str(v) for v in (*xyz, roll, pitch, yaw)))
    assert np.allclose(parse_pose(pose_option(T)), T, atol=1e-12)


def test_pose_option_of_a_look_at_camera():
    renderer = SCENE.renderer()
    assert np.allclose(parse_pose(pose_option(renderer.T_world_camera)), renderer.T_world_camera, atol=1e-12)


def test_the_command_writes_a_recording_once_and_says_how_to_play_it(tmp_path):
    import json

    scene = {"resolution_scale": 0.25, "fps": 15.0, "person": [[0.0, -2.5, -1.6], [1.0, -1.0, -0.8]]}
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    out = tmp_path / "walk.db3"

    def synthesise():
        return subprocess.run(
            [sys.executable, "-m", "drapecell.core.cli", "synthesise-recording", str(tmp_path / "scene.json"), str(out)]
            + ["--seconds", "0.5", "--arm-joints-deg", "0,-90,90,-90,-90,0"],
            capture_output=True,
            text=True,
            timeout=120,
        )

    first = synthesise()
    assert first.returncode == 0, first.stderr
    assert f"wrote {out}: 8 frames, 212x120 @ 15 fps" in first.stdout
    play = first.stdout.split("play it: ", 1)[1].split()
    assert f"playback={out}" in play and "width=212" in play and "fps=15" in play
    pose = next(a.split("=", 1)[1] for a in play if a.startswith("pose="))
    assert np.allclose(parse_pose(pose), CellScene(**scene).renderer().T_world_camera, atol=1e-12)
    size = out.stat().st_size
    again = synthesise()  # an existing recording is never overwritten
    assert again.returncode == 2 and "exists" in again.stderr and "Traceback" not in again.stderr, again.stderr
    assert out.stat().st_size == size
