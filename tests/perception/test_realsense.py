"""RealSense playback: a recording made here with pyrealsense2's software device and recorder, of a
known scene, read back through the reader and the dataset import, checked against the scene.

The scene, in the mould (world) frame: a table at z = 0 and a box whose top is a 0.20 × 0.16 m
plate at z = 0.15 m that moves 10 mm along +x per frame, carrying the roller's ArUco marker (id 1,
70 mm) face up; a D455-like depth camera (1/5 resolution) 1.0 m above the origin looking straight
down, its colour imager (full 848 × 480, so the marker is about 35 px wide) 59 mm along the
camera's x and turned by 0.5° and 1.5° about x and y. Depth is in millimetres (1000 units on the table, 850 on the box); colour is red on
the box, the marker black and white, blue on the table at x < 0 and green at x ≥ 0, rendered
from the colour imager's own viewpoint so that only a correct colour-to-depth alignment gives
each point its colour.
"""

from __future__ import annotations

import functools
from pathlib import Path

import h5py
import numpy as np
import pyrealsense2 as rs
import pytest
from drapecell.core.errors import DrapecellError
from drapecell.core.learning.dataset import load_recordings, mould_clouds
from drapecell.core.learning.demos import default_tools
from drapecell.core.learning.recordings import LABEL_UNKNOWN, import_recording
from drapecell.core.perception.aruco import detect_tools
from drapecell.core.perception.camera_model import (
    color_from_depth_camera,
    d455_color,
    d455_depth,
    look_at,
)
from drapecell.core.perception.cloud import Box
from drapecell.core.perception.realsense import RecordingError, open_recording
from drapecell.core.perception.scene import MARKER_LENGTH_M, aruco_bits
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

FRAMES = 5
FPS = 30
DEPTH_SCALE = 0.001
CAMERA_HEIGHT = 1.0
TOP_Z, HALF_X, HALF_Y, STEP_X = 0.15, 0.10, 0.08, 0.010
RED, BLUE, GREEN = (200, 30, 30), (30, 30, 200), (30, 200, 30)
DEPTH_INTR, COLOR_INTR = d455_depth(0.2), d455_color(1.0)
MARKER_ID, MARKER_OFFSET_X = 1, 0.02  # the roller's marker, its centre 20 mm along +x from the box's
MARKER_BITS = np.pad(aruco_bits(MARKER_ID), 1, constant_values=1)  # with its white quiet zone
MARKER_CELL = MARKER_LENGTH_M / (MARKER_BITS.shape[0] - 2)
T_DEPTH_COLOR = color_from_depth_camera()  # 59 mm along x, turned a little as a real imager is
T_DEPTH_COLOR[:3, :3] = Rotation.from_euler("xy", [0.5, 1.5], degrees=True).as_matrix()
T_WORLD_CAMERA = look_at((0.0, 0.0, CAMERA_HEIGHT), (0.0, 0.0, 0.0))
# From solvePnP on the 35 px marker, measured: its centre is within 0.5 mm of the truth across
# the colour camera's view and 9-13 mm off along it (about 0.5 px of the marker's width), and its
# tilt is up to 11° off (seen nearly face-on, IPPE's two solutions are alike), which the flange
# 0.16 m from the marker turns into centimetres. So the centre is what is checked.
MARKER_TOL_ACROSS_M, MARKER_TOL_ALONG_M = 0.002, 0.020
CAMERA_POSE = "0,0,1,180,0,0"  # the same pose as x,y,z [m], roll, pitch, yaw [deg]


def hit(origin: np.ndarray, direction: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(world point, on the box top) where world rays first meet the scene."""
    shift = frame * STEP_X
    s = (TOP_Z - origin[2]) / direction[..., 2]
    p = origin + s[..., None] * direction
    top = (np.abs(p[..., 0] - shift) <= HALF_X) & (np.abs(p[..., 1]) <= HALF_Y)
    s_table = -origin[2] / direction[..., 2]
    return np.where(top[..., None], p, origin + s_table[..., None] * direction), top


def rays(intr, T_world_cam: np.ndarray, u: np.ndarray | None = None, v: np.ndarray | None = None) -> np.ndarray:
    """World directions through pixels (u, v) [px] (default: every pixel centre)."""
    if u is None:
        u, v = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    d = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], axis=-1)
    return d @ T_world_cam[:3, :3].T


def T_world_marker(frame: int) -> np.ndarray:
    """The marker lies on the box top, its x and y along the world's, facing up (+z)."""
    T = np.eye(4)
    T[:3, 3] = (frame * STEP_X + MARKER_OFFSET_X, 0.0, TOP_Z)
    return T


def on_marker(p: np.ndarray, top: np.ndarray, frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(inside the marker with its quiet zone, white there) for points ``p`` on the box top."""
    half = MARKER_BITS.shape[0] * MARKER_CELL / 2.0
    mx, my = p[..., 0] - T_world_marker(frame)[0, 3], p[..., 1]
    inside = top & (np.abs(mx) < half) & (np.abs(my) < half)
    col = np.clip(((mx + half) / MARKER_CELL).astype(int), 0, MARKER_BITS.shape[1] - 1)
    row = np.clip(((half - my) / MARKER_CELL).astype(int), 0, MARKER_BITS.shape[0] - 1)
    return inside, MARKER_BITS[row, col] == 1


def scene_color(p: np.ndarray, top: np.ndarray, frame: int) -> np.ndarray:
    out = np.where((p[..., 0] < 0)[..., None], np.array(BLUE, np.uint8), np.array(GREEN, np.uint8))
    out = np.where(top[..., None], np.array(RED, np.uint8), out)
    inside, white = on_marker(p, top, frame)
    return np.where(inside[..., None], np.where(white, 255, 0)[..., None], out).astype(np.uint8)


@functools.cache
def render(frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth [units] in the depth camera, colour in the colour camera) of one frame.

    Around the marker, colour is the mean of 4 × 4 rays per pixel, as a real imager integrates
    over its pixel: hard-edged (one ray) cells put every corner on the pixel grid, which cost the
    marker's pose about 2 % of its distance and 11° of tilt.
    """
    p, _ = hit(T_WORLD_CAMERA[:3, 3], rays(DEPTH_INTR, T_WORLD_CAMERA), frame)
    z_cam = CAMERA_HEIGHT - p[..., 2]  # the camera looks straight down: z-depth is the height difference
    depth = np.rint(z_cam / DEPTH_SCALE).astype(np.uint16)
    T_world_color = T_WORLD_CAMERA @ T_DEPTH_COLOR
    origin = T_world_color[:3, 3]
    pc, top = hit(origin, rays(COLOR_INTR, T_world_color), frame)
    color = scene_color(pc, top, frame)
    rows, cols = np.nonzero(on_marker(pc, top, frame)[0])
    r0, r1, c0, c1 = rows.min() - 1, rows.max() + 2, cols.min() - 1, cols.max() + 2
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    v, u = np.meshgrid(np.arange(r0, r1), np.arange(c0, c1), indexing="ij")
    u = u[..., None, None] + sub[None, None, None, :]
    v = v[..., None, None] + sub[None, None, :, None]
    u, v = np.broadcast_arrays(u, v)
    ps, tops = hit(origin, rays(COLOR_INTR, T_world_color, u, v), frame)
    color[r0:r1, c0:c1] = np.rint(scene_color(ps, tops, frame).mean(axis=(2, 3))).astype(np.uint8)
    return depth, color


def _rs_intrinsics(intr) -> rs.intrinsics:
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
    i.model, i.coeffs = rs.distortion.none, [0.0] * 5
    return i


def write_recording(
    path: Path, frames: int = FRAMES, *, depth: bool = True, color: bool = True, compressed: bool = False, drop_color: tuple[int, ...] = ()
) -> None:
    """A recording of the scene made with a software device and the recorder (uncompressed unless
    asked, as the RealSense Viewer records); the colour frames in ``drop_color`` are left out."""
    dev = rs.software_device()
    streams = []

    def add(name, kind, uid, bpp, fmt, intr):
        sensor = dev.add_sensor(name)
        vs = rs.video_stream()
        vs.type, vs.index, vs.uid, vs.fps, vs.bpp, vs.fmt = kind, 0, uid, FPS, bpp, fmt
        vs.width, vs.height, vs.intrinsics = intr.width, intr.height, _rs_intrinsics(intr)
        streams.append((sensor, sensor.add_video_stream(vs), uid, bpp))
        return sensor

    if depth:
        add("Depth", rs.stream.depth, 0, 2, rs.format.z16, DEPTH_INTR).add_read_only_option(rs.option.depth_units, DEPTH_SCALE)
    if color:
        add("Color", rs.stream.color, 1, 3, rs.format.rgb8, COLOR_INTR)
    if depth and color:
        T_color_depth = np.linalg.inv(T_DEPTH_COLOR)
        e = rs.extrinsics()
        e.rotation = T_color_depth[:3, :3].T.ravel().tolist()  # column-major
        e.translation = T_color_depth[:3, 3].tolist()
        streams[0][1].register_extrinsics_to(streams[1][1], e)
    recorder = rs.recorder(str(path), dev, compressed)
    sink = rs.frame_queue(4 * frames)
    for sensor, profile, _, _ in streams:
        sensor.open(profile)
        sensor.start(sink)
    for i in range(frames):
        images = render(i)
        for sensor, profile, which, bpp in streams:
            if which == 1 and i in drop_color:
                continue
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(images[which])
            f.bpp, f.stride = bpp, bpp * profile.as_video_stream_profile().width()
            f.timestamp, f.domain, f.frame_number = i * 1000.0 / FPS, rs.timestamp_domain.hardware_clock, i
            f.profile = profile.as_video_stream_profile()
            sensor.on_video_frame(f)
    for sensor, _, _, _ in streams:
        sensor.stop()
        sensor.close()
    del recorder  # the file is complete when the recorder is released


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rs") / "scene.db3"
    write_recording(path)
    return path


def test_playback_gives_every_frame_with_its_depth_intrinsics_and_timestamps(recording):
    with open_recording(recording) as rec:
        info = rec.info
        frames = list(rec.frames())
    assert len(frames) == FRAMES and rec.unpaired == 0
    assert info.depth_scale == pytest.approx(DEPTH_SCALE, rel=1e-6)
    assert info.depth.fps == FPS and info.depth.format == "z16" and info.color.format == "rgb8"
    for got, want in ((info.depth.intrinsics, DEPTH_INTR), (info.color.intrinsics, COLOR_INTR)):
        assert (got.width, got.height) == (want.width, want.height)
        assert np.allclose([got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], atol=1e-4)
    assert np.allclose(info.T_depth_color, T_DEPTH_COLOR, atol=1e-6)
    assert [f.index for f in frames] == list(range(FRAMES))
    assert np.allclose([f.t_s for f in frames], np.arange(FRAMES) / FPS, atol=1e-6)
    for i, f in enumerate(frames):
        depth, color = render(i)
        assert np.array_equal(f.depth, depth) and np.array_equal(f.color, color)  # uncompressed: bit-exact
        assert set(np.unique(f.depth)) == {850, 1000}
        assert np.allclose(np.unique(f.depth_m), [0.85, 1.0], atol=1e-6)


def test_a_compressed_recording_plays_back_the_same(tmp_path):
    """The Viewer compresses recordings by default; depth and colour still come back bit-exact."""
    path = tmp_path / "compressed.db3"
    write_recording(path, 3, compressed=True)
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert len(frames) == 3
    for i, f in enumerate(frames):
        depth, color = render(i)
        assert np.array_equal(f.depth, depth) and np.array_equal(f.color, color)


def test_a_frame_without_its_partner_is_left_out(tmp_path):
    path = tmp_path / "gap.db3"
    write_recording(path, 4, drop_color=(1,))
    with open_recording(path) as rec:
        frames = list(rec.frames())
    assert [round(f.t_s * FPS) for f in frames] == [0, 2, 3] and rec.unpaired == 1
    assert np.array_equal(frames[1].depth, render(2)[0])


def test_stopping_early_releases_the_recording(recording):
    with open_recording(recording) as rec:
        first = next(iter(rec.frames()))
    assert first.index == 0
    with open_recording(recording) as again:  # the file opens and plays in full again
        assert len(list(again.frames())) == FRAMES


def test_deprojected_cloud_is_the_scene(recording):
    """Every point lies on the table or the box top (within 0.1 mm) where the scene puts it, and
    at least 97 % carry the colour the colour camera sees there (the rest: pixel rounding at edges)."""
    with open_recording(recording) as rec:
        for f in rec.frames():
            cloud = rec.cloud(f, T_WORLD_CAMERA)
            xyz, rgb = cloud[:, :3].astype(float), np.rint(cloud[:, 3:] * 255).astype(np.uint8)
            assert len(cloud) == DEPTH_INTR.width * DEPTH_INTR.height  # every pixel has depth, none repeats
            on_top = np.abs(xyz[:, 2] - TOP_Z) < 1e-4
            assert np.all(on_top | (np.abs(xyz[:, 2]) < 1e-4))
            shift = f.index * STEP_X
            assert np.all(np.abs(xyz[on_top, 0] - shift) <= HALF_X + 1e-4)
            assert np.all(np.abs(xyz[on_top, 1]) <= HALF_Y + 1e-4)
            area = on_top.sum() * (0.85 / DEPTH_INTR.fx) * (0.85 / DEPTH_INTR.fy)
            assert area == pytest.approx(4 * HALF_X * HALF_Y, rel=0.08)
            T_world_color = T_WORLD_CAMERA @ rec.info.T_depth_color
            origin = T_world_color[:3, 3]
            p, top = hit(origin, xyz - origin, f.index)  # what the colour camera sees towards each point
            want = scene_color(p, top, f.index)
            pc = (xyz - origin) @ T_world_color[:3, :3]  # in the colour camera: outside its image is black
            u = np.rint(pc[:, 0] / pc[:, 2] * COLOR_INTR.fx + COLOR_INTR.cx)
            v = np.rint(pc[:, 1] / pc[:, 2] * COLOR_INTR.fy + COLOR_INTR.cy)
            want[(u < 0) | (u >= COLOR_INTR.width) | (v < 0) | (v >= COLOR_INTR.height)] = 0
            assert np.mean(np.all(rgb == want, axis=1)) >= 0.97
            margin = 0.85 / DEPTH_INTR.fx  # one depth pixel on the box top
            inner = on_top & (np.abs(xyz[:, 0] - shift) < HALF_X - margin) & (np.abs(xyz[:, 1]) < HALF_Y - margin)
            plain = (
                inner
                & ~on_marker(xyz, on_top, f.index)[0]
                & (np.abs(xyz[:, 0] - T_world_marker(f.index)[0, 3]) > MARKER_BITS.shape[0] * MARKER_CELL / 2 + margin)
            )
            assert plain.sum() > 10 and np.all(rgb[plain] == RED)


def test_import_appends_a_recording_the_dataset_reader_opens(recording, tmp_path):
    """The command end to end, twice into one file: load_recordings reads both; the clouds are the
    scene's, cropped to the tray's box; the tool's marker names the tool and gives its pose."""
    from drapecell.core.cli import app

    ds = tmp_path / "real.h5"
    args = [
        "dataset",
        "import",
        str(recording),
        "--dataset",
        str(ds),
        "--mould",
        "tray",
        "--tool",
        "roller",
        "--camera-pose",
        CAMERA_POSE,
        "--points",
        "256",
        "--split",
        "val",
    ]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    again = CliRunner().invoke(app, args[:-4] + ["--id", "second"])  # appended to the same file, its M kept
    assert again.exit_code == 0, again.output
    recs = {r.id: r for r in load_recordings(ds)}
    assert set(recs) == {"real_scene", "second"}
    r = recs["real_scene"]
    assert r.mould == "tray" and r.tool_truth == "roller" and r.tool == "roller" and r.split == "val"
    assert recs["second"].split == "train"
    assert r.points.shape == (FRAMES, 256, 6) and np.isfinite(r.points).all()
    with h5py.File(ds, "r") as f:
        lo, hi = f["moulds/tray/box"][()]
        box = Box(tuple(lo), tuple(hi))
        g = f["recordings/real_scene"]
        assert f.attrs["points"] == 256 and not g.attrs["ground_truth"] and g.attrs["source"] == "realsense"
        assert np.isnan(g["T_world_flange"][()]).all()
        aruco = g["aruco_T_world_flange"][()]
        assert np.allclose(g["t"][()], np.arange(FRAMES) / FPS, atol=1e-6)
        assert np.allclose(g["T_world_camera"][()], T_WORLD_CAMERA, atol=1e-9)
    assert (r.label == LABEL_UNKNOWN).all()
    assert box.contains(r.points[..., :3]).all()
    assert np.all((np.abs(r.points[..., 2] - TOP_Z) < 1e-4) | (np.abs(r.points[..., 2]) < 1e-4))
    for i in range(FRAMES):  # the sampled box-top points sit on the moved box
        top = np.abs(r.points[i, :, 2] - TOP_Z) < 1e-4
        assert top.sum() > 10 and np.all(np.abs(r.points[i, top, 0] - i * STEP_X) <= HALF_X + 1e-4)
    assert "tray" in mould_clouds(ds)
    tools = default_tools()
    T_world_color = T_WORLD_CAMERA @ T_DEPTH_COLOR
    for i in range(FRAMES):  # the tool's pose from its marker, in every frame
        seen = detect_tools(render(i)[1], COLOR_INTR, T_world_color, {t.marker_id: t for t in tools.values()})
        assert np.allclose(aruco[i], seen[0].T_world_flange, atol=1e-6)  # the import's camera and colour pose are right
        centre = (aruco[i] @ tools["roller"].T_flange_marker)[:3, 3]
        err = (centre - T_world_marker(i)[:3, 3]) @ T_world_color[:3, :3]  # in the colour camera's axes
        assert np.all(np.abs(err[:2]) < MARKER_TOL_ACROSS_M) and abs(err[2]) < MARKER_TOL_ALONG_M


def test_import_refuses_a_camera_pose_that_sees_nothing_of_the_mould(recording, tmp_path):
    ds = tmp_path / "bad.h5"
    T_far = T_WORLD_CAMERA.copy()
    T_far[0, 3] = 5.0
    with pytest.raises(DrapecellError, match="no depth inside mould 'tray'"):
        import_recording(recording, ds, mould="tray", tool="roller", T_world_camera=T_far)
    assert not ds.exists()  # nothing written


@pytest.mark.parametrize(
    "args, message",
    [
        (["--tool", "brush"], "--tool 'brush': unknown"),
        (["--mould", "teapot"], "--mould 'teapot': not in the dataset and not an example mould"),
        (["--camera-pose", "0,0,1"], "expected six comma-separated numbers"),
        (["--split", "later"], "--split 'later'"),
    ],
)
def test_import_names_a_bad_option(recording, tmp_path, args, message):
    from drapecell.core.cli import app

    base = {"--dataset": str(tmp_path / "x.h5"), "--mould": "tray", "--tool": "roller", "--camera-pose": CAMERA_POSE}
    base.update(dict(zip(args[::2], args[1::2])))
    result = CliRunner().invoke(app, ["dataset", "import", str(recording), *sum(base.items(), ())])
    assert result.exit_code == 2 and message in result.output, result.output


def test_missing_file(tmp_path):
    with pytest.raises(RecordingError, match="no such file"):
        open_recording(tmp_path / "gone.db3")


def test_wrong_extension(tmp_path):
    path = tmp_path / "scene.mp4"
    path.write_bytes(b"\0" * 16)
    with pytest.raises(RecordingError, match="recordings are .db3"):
        open_recording(path)


def test_not_a_recording(tmp_path):
    path = tmp_path / "notes.db3"
    path.write_text("not a database")
    with pytest.raises(RecordingError, match="notes.db3: not a RealSense recording"):
        open_recording(path)


def test_an_unreadable_bag_names_the_conversion(tmp_path):
    path = tmp_path / "old.bag"
    path.write_text("not a bag")
    with pytest.raises(RecordingError, match="convert_bag_to_db3"):
        open_recording(path)


@pytest.mark.parametrize("missing, message", [("depth", "no depth stream"), ("color", "no colour stream")])
def test_a_recording_without_depth_or_colour(tmp_path, missing, message):
    path = tmp_path / f"no_{missing}.db3"
    write_recording(path, 2, depth=missing != "depth", color=missing != "color")
    with pytest.raises(RecordingError, match=message):
        open_recording(path)


def test_the_cli_reports_a_bad_recording_in_one_line(tmp_path):
    from drapecell.core.cli import app

    result = CliRunner().invoke(
        app,
        [
            "dataset",
            "import",
            str(tmp_path / "gone.db3"),
            "--dataset",
            str(tmp_path / "x.h5"),
            "--mould",
            "tray",
            "--tool",
            "roller",
            "--camera-pose",
            CAMERA_POSE,
        ],
    )
    assert result.exit_code == 2 and "gone.db3: no such file" in result.output
    assert "Traceback" not in result.output
