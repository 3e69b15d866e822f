"""The live RealSense backend against a pyrealsense2 software device streaming at 30 fps.

The scene, in the cell (world) frame: a table at z = 0 painted in a 30 mm checker (blue and
green), a red box whose top is a 0.20 × 0.16 m plate at z = 0.15 m moving 5 mm along +x per
frame; the depth camera 1.0 m above the origin looking straight down, the colour imager 59 mm
along its x. The colour imager's lens distorts (inverse Brown-Conrady, as the SDK describes the
stream): its raw image is rendered through that lens, so only frames whose distortion was
removed get the checker right on every depth pixel.
"""

from __future__ import annotations

import functools
import threading

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from drapecell.core.messages import CameraInfo, Command, decode, decode_rgbd, device_key
from drapecell.core.perception.camera_model import Intrinsics, color_from_depth_camera, d455_color, d455_depth, look_at
from drapecell.core.perception.lens import Lens, _brown_conrady
from drapecell.drivers.camera.realsense import RealSenseCamera, RealSenseOptions

from soft_d455 import SERIAL, SoftD455

FPS = 30
DEPTH_INTR, COLOR_INTR = d455_depth(0.25), d455_color(0.5)  # 212 × 120 and 424 × 240: light on a shared machine
T_DEPTH_COLOR = color_from_depth_camera()
T_WORLD_CAMERA = look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0))
COLOR_LENS = Lens("inverse_brown_conrady", (0.12, -0.03, 0.002, -0.001, 0.0))
TOP_Z, HALF_X, HALF_Y, STEP_X, SQUARE = 0.15, 0.10, 0.08, 0.005, 0.05
CYCLE = 12  # distinct frames, fed over and over (rendering each anew would load the machine)
RED, BLUE, GREEN = np.array([200, 30, 30], np.uint8), np.array([30, 30, 200], np.uint8), np.array([30, 200, 30], np.uint8)
POSE = "0,0,1,180,0,0"  # T_WORLD_CAMERA as x,y,z,roll,pitch,yaw


def hit(origin, directions, frame):
    """World points where rays first meet the scene, and whether on the box top."""
    s = (TOP_Z - origin[2]) / directions[..., 2]
    p = origin + s[..., None] * directions
    top = (np.abs(p[..., 0] - frame * STEP_X) <= HALF_X) & (np.abs(p[..., 1]) <= HALF_Y)
    table = origin - origin[2] / directions[..., 2][..., None] * directions
    return np.where(top[..., None], p, table), top


def paint(p, top):
    checker = ((np.floor(p[..., 0] / SQUARE) + np.floor(p[..., 1] / SQUARE)) % 2 == 0)[..., None]
    return np.where(top[..., None], RED, np.where(checker, BLUE, GREEN))


def rays(intr: Intrinsics, T_world_cam, lens: Lens | None = None):
    u, v = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    x, y = (u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy
    if lens is not None:  # a raw pixel of an inverse-Brown-Conrady stream: its coefficients give the ideal ray
        x, y = _brown_conrady(x, y, np.asarray(lens.coeffs), modified=False)
    return np.stack([x, y, np.ones_like(x)], axis=-1) @ np.asarray(T_world_cam)[:3, :3].T


def render(frame: int) -> tuple[np.ndarray, np.ndarray]:
    """(depth [mm] in the depth camera, raw colour through the colour lens) of device frame ``frame``."""
    return _render(frame % CYCLE)


@functools.cache
def _render(frame: int) -> tuple[np.ndarray, np.ndarray]:
    p, _ = hit(T_WORLD_CAMERA[:3, 3], rays(DEPTH_INTR, T_WORLD_CAMERA), frame)
    depth = np.rint((1.0 - p[..., 2]) / 0.001).astype(np.uint16)
    T_world_color = T_WORLD_CAMERA @ T_DEPTH_COLOR
    pc, top = hit(T_world_color[:3, 3], rays(COLOR_INTR, T_world_color, COLOR_LENS), frame)
    return depth, paint(pc, top).astype(np.uint8)


def expected_colour(frame: int) -> tuple[np.ndarray, np.ndarray]:
    """What each depth pixel's world point is painted, and where that is safe to check (not within
    a colour-pixel of a box or checker edge, nor hidden from the colour imager by the box)."""
    frame %= CYCLE
    p, top = hit(T_WORLD_CAMERA[:3, 3], rays(DEPTH_INTR, T_WORLD_CAMERA), frame)
    edge = 0.010  # two colour pixels at 1 m: bilinear resampling blends across an edge
    fx, fy = (p[..., 0] / SQUARE) % 1.0, (p[..., 1] / SQUARE) % 1.0
    away = (np.minimum(fx, 1 - fx) * SQUARE > edge) & (np.minimum(fy, 1 - fy) * SQUARE > edge)
    bx, by = np.abs(p[..., 0] - frame * STEP_X), np.abs(p[..., 1])
    near_box = (bx < HALF_X + 0.06) & (by < HALF_Y + 0.06) & ~top
    inner_top = top & (bx < HALF_X - edge) & (by < HALF_Y - edge)
    return paint(p, top), (away & ~near_box & ~top) | inner_top


@pytest.fixture
def soft_camera():
    for k in range(CYCLE):
        render(k)
    cam = SoftD455(DEPTH_INTR, COLOR_INTR, T_DEPTH_COLOR, FPS, color_lens=COLOR_LENS)
    yield cam
    cam.stop()


def live(cam: SoftD455, **options) -> RealSenseCamera:
    settings = RealSenseOptions(
        pose=POSE,
        width=DEPTH_INTR.width,
        height=DEPTH_INTR.height,
        fps=FPS,
        color_width=COLOR_INTR.width,
        color_height=COLOR_INTR.height,
        **options,
    )
    return RealSenseCamera(cam.device, settings, "top", T_WORLD_CAMERA)


def take(camera: RealSenseCamera, n: int, timeout_s: float = 20.0):
    out = []
    deadline = threading.Event()
    timer = threading.Timer(timeout_s, deadline.set)
    timer.start()
    try:
        while len(out) < n and not deadline.is_set():
            got = camera.capture(0.0)
            if got is not None:
                out.append(got)
    finally:
        timer.cancel()
    assert len(out) == n, f"{len(out)} of {n} frames"
    return out


def test_the_node_streams_the_live_camera_on_the_bus_with_its_serial_intrinsics_and_drops_counted(bus, soft_camera):
    from drapecell.drivers.camera.node import CameraNode

    frames, enough = [], threading.Event()

    def on_frame(_key, payload):
        frames.append(decode_rgbd(payload))
        if len(frames) >= 20:
            enough.set()

    handle = bus.subscribe(device_key("sim", "camera", "top", "rgbd"), on_frame)
    camera = live(soft_camera)
    node = CameraNode(bus, "sim", "top", camera)
    node.start()
    soft_camera.run(render)
    try:
        info = decode(CameraInfo, bus.request(device_key("sim", "camera", "top", "info"), Command()))
        assert info.serial == SERIAL and "D455" in info.model and info.fps == FPS
        assert (info.width, info.height) == (DEPTH_INTR.width, DEPTH_INTR.height)
        assert info.intrinsics.fx == pytest.approx(DEPTH_INTR.fx, rel=1e-6)
        assert info.depth_scale == pytest.approx(0.001)
        assert enough.wait(90.0), f"{len(frames)} frames"
    finally:
        node.shutdown()
        camera.close()
        handle.close()
    headers = [h for h, _, _ in frames]
    numbers = [h.frame_number for h in headers]
    assert numbers == sorted(set(numbers)), "device frames in order, none twice"
    # every device frame since the first is on the bus or counted as dropped (a loaded machine may
    # drop some; whether none are at full resolution is bench/bench_realsense.py's question)
    assert [h.dropped for h in headers] == [n - numbers[0] - i for i, n in enumerate(numbers)]
    assert all(h.t_capture is not None for h in headers)
    stamps = np.array([h.t_capture for h in headers])  # the device's capture times (system clock domain)
    assert np.all(np.diff(stamps) > 0) and np.all(stamps <= np.array([h.t for h in headers]))
    header, color, depth = frames[-1]
    k = header.frame_number
    assert np.array_equal(depth, render(k)[0])
    assert np.allclose(header.T_world_camera, T_WORLD_CAMERA, atol=1e-9)


def test_distortion_is_removed_before_colour_is_aligned_to_depth(soft_camera):
    camera = live(soft_camera)
    soft_camera.run(render, count=120)
    try:
        color, depth, fields = take(camera, 3)[-1]
    finally:
        camera.close()
    want, check = expected_colour(fields["frame_number"])
    right = (color == want).all(axis=2)
    assert check.sum() > 0.2 * check.size
    assert right[check].mean() > 0.995
    # the same raw frame aligned as if the lens were a pinhole paints a good part of the table wrong
    from drapecell.core.perception.align import ColorLookup

    naive = ColorLookup(DEPTH_INTR, COLOR_INTR, T_DEPTH_COLOR)(depth, render(fields["frame_number"])[1], 0.001)
    assert (naive == want).all(axis=2)[check].mean() < 0.95


def test_missing_device_frames_are_counted_as_dropped(soft_camera):
    camera = live(soft_camera)
    soft_camera.run(render, count=40, skip=(10, 11, 12))
    got, idle = [], 0
    try:
        # until the device has sent its 37 frames and nothing more came for a second
        deadline = threading.Event()
        threading.Timer(60.0, deadline.set).start()
        while idle < 10 and not deadline.is_set():
            frame = camera.capture(0.0)
            if frame is not None:
                got.append(frame[2])
            idle = 0 if frame is not None or soft_camera.pushed < 37 else idle + 1
    finally:
        camera.close()
    numbers = [f["frame_number"] for f in got]
    assert numbers == sorted(set(numbers)) and not {10, 11, 12} & set(numbers)
    # every device frame after the first published one is published or counted, exactly
    for a, b in zip(got, got[1:]):
        assert b["dropped"] - a["dropped"] == b["frame_number"] - a["frame_number"] - 1
    assert got[-1]["dropped"] >= 3 and numbers[-1] > 12


def test_a_recording_of_the_live_camera_imports_into_the_dataset_unchanged(soft_camera, tmp_path):
    from drapecell.core.learning.dataset import load_recordings
    from drapecell.core.learning.recordings import import_recording
    from drapecell.core.perception.realsense import open_recording

    path = tmp_path / "live.db3"
    camera = live(soft_camera, record=path)
    soft_camera.run(render, count=60)
    try:
        take(camera, 5, timeout_s=60.0)
    finally:
        soft_camera.stop()
        camera.close()
    with open_recording(path) as rec:
        assert SERIAL in rec.info.device and rec.info.color.distortion == "inverse_brown_conrady"
        assert rec.info.depth.intrinsics.width == DEPTH_INTR.width and rec.info.depth_scale == pytest.approx(0.001)
        first = next(iter(rec.frames()))
        assert any(np.array_equal(first.depth, render(k)[0]) for k in range(CYCLE))  # bit-exact as the device sent it
    report = import_recording(path, tmp_path / "real.h5", mould="tray", tool="roller", T_world_camera=T_WORLD_CAMERA, points=128)
    assert report.frames >= 5
    (rec,) = load_recordings(tmp_path / "real.h5")
    assert rec.points.shape[1:] == (128, 6) and np.isfinite(rec.points).all()


def test_a_missing_camera_is_one_line_and_exit_2(tmp_path):
    import subprocess
    import sys

    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "drapecell.core.cli",
            "driver",
            "camera",
            "--backend",
            "realsense",
            "--option",
            f"pose={POSE}",
            "--option",
            "serial=123456789",
            "--name",
            "top",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2
    assert "no RealSense with serial 123456789; connected: none" in result.stderr and "Traceback" not in result.stderr


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.floats(-0.2, 0.2), st.floats(-0.1, 0.1), st.floats(-0.01, 0.01), st.floats(-0.01, 0.01), st.floats(-0.05, 0.05))
def test_brown_conrady_is_opencvs_and_the_inverse_model_inverts(k1, k2, p1, p2, k3):
    import cv2

    coeffs = (k1, k2, p1, p2, k3)
    x, y = np.meshgrid(np.linspace(-0.6, 0.6, 7), np.linspace(-0.4, 0.4, 5))
    xd, yd = Lens("brown_conrady", coeffs).distort(x, y)
    pts = np.stack([x.ravel(), y.ravel(), np.ones(x.size)], axis=1)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), np.eye(3), np.asarray(coeffs))
    assert np.allclose(np.c_[xd.ravel(), yd.ravel()], ref.reshape(-1, 2), atol=1e-9)
    xi, yi = Lens("inverse_brown_conrady", coeffs).distort(x, y)
    back = _brown_conrady(xi, yi, np.asarray(coeffs), modified=False)
    assert np.allclose(back[0], x, atol=1e-7) and np.allclose(back[1], y, atol=1e-7)


def test_the_precomputed_lookup_aligns_as_the_projects_alignment_does():
    from scipy.spatial.transform import Rotation

    from drapecell.core.perception.align import ColorLookup, align_color_to_depth, deproject

    rng = np.random.default_rng(7)
    depth = rng.integers(0, 3000, (DEPTH_INTR.height, DEPTH_INTR.width)).astype(np.uint16)
    color = rng.integers(0, 255, (COLOR_INTR.height, COLOR_INTR.width, 3)).astype(np.uint8)
    T = color_from_depth_camera()
    T[:3, :3] = Rotation.from_euler("xy", [0.5, 1.5], degrees=True).as_matrix()
    fast = ColorLookup(DEPTH_INTR, COLOR_INTR, T)(depth, color, 0.001)
    reference = align_color_to_depth(deproject(depth, DEPTH_INTR, 0.001), color, COLOR_INTR, T)
    assert (fast == reference).all(axis=2).mean() > 0.9999  # float32 ties at half a pixel may round apart
    assert (fast[depth == 0] == 0).all()
