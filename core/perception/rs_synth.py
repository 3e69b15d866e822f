"""A synthesised RealSense recording of a cell scene, to rehearse a cell on recorded data.

The sim camera's renderer (the same scene, intrinsics, noise and seed) draws every frame of a
``CellScene`` — the mould, the arm standing at given joints, a scripted person walking on their
own clock from the start of the recording — and the frames are written by pyrealsense2 itself:
a ``SoftwareRealSense`` wrapped in ``rs.recorder``. The file is then an ordinary ``.db3`` that the
SDK's playback device reads, so the live backend streams it (``playback`` option) through the
very code path a camera on USB takes, in another process.

The frames are pushed in real time at the frame rate: measured with pyrealsense2 2.59.1, the
recorder stamps each frame with the time it arrived, and real-time playback paces by those
stamps (45 frames pushed at once played back in 46 ms whatever their own timestamps said).
Rendering is done first, so a slow renderer cannot stretch the recording.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DrapecellError
from .cell_scene import CellScene
from .rs_software import NAME, SERIAL, SoftwareRealSense


@dataclass(frozen=True)
class SynthesisedRecording:
    """What was written: the file, its mode and length, and the options to play it back."""

    path: Path
    frames: int
    fps: int
    width: int
    height: int
    duration_s: float  # [s] frames / fps
    pose: str  # the depth camera's pose as the realsense backend's ``pose`` option takes it
    serial: str
    late_s_max: float  # [s] the latest a frame reached the recorder after its slot


def pose_option(T_world_camera: np.ndarray) -> str:
    """A 4 × 4 pose as ``x,y,z,roll,pitch,yaw`` [m, deg; fixed axes x, y, z], the form the
    camera backends' ``pose`` option reads, to full precision."""
    from scipy.spatial.transform import Rotation

    T = np.asarray(T_world_camera, dtype=float)
    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz", degrees=True)
    return ",".join(repr(float(v)) for v in (*T[:3, 3], *rpy))


def render_frames(scene: CellScene, count: int, arm_joints=None, renderer=None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``count`` frames of ``scene`` at its frame rate as (depth [units] in the depth camera,
    colour in the colour camera), the arm (if the scene has one) standing at ``arm_joints``
    [rad] (default: the UR home pose), the person at ``k / fps`` s. ``renderer``: the scene's, if made."""
    from .scene import robot_mesh

    renderer = renderer or scene.renderer()
    person = scene.person_model()
    still = []
    if scene.robot:
        from ..robot import HOME_JOINTS_RAD, load_robot

        robot = load_robot(scene.robot)
        q = np.asarray(HOME_JOINTS_RAD if arm_joints is None else arm_joints, dtype=float)
        if q.shape != (robot.dof,):
            raise DrapecellError(f"arm joints: {robot.dof} values for the {scene.robot}, got {q.size}")
        still.append(robot_mesh(robot, q))
    frames = []
    for k in range(count):
        t = k / scene.fps
        frame = renderer.render(still + ([person.mesh(t)] if person is not None else []), t)
        frames.append((frame.depth, frame.color))
    return frames


def _record(camera: SoftwareRealSense, path: Path, frames: list[tuple[np.ndarray, np.ndarray]]) -> float:
    """Push ``frames`` through ``rs.recorder`` into ``path`` at the frame rate; the latest push [s].
    The recorder and its sensors are released on return, which completes the file."""
    rs = camera.rs
    recorder = rs.recorder(str(path), camera.device)
    sensors = list(recorder.query_sensors())
    for sensor in sensors:
        sensor.open(sensor.get_stream_profiles()[0])
        sensor.start(lambda _frame: None)  # the recorder writes what its sensors deliver
    late = 0.0
    try:
        t0 = time.perf_counter()
        for k, (depth, color) in enumerate(frames):
            slot = t0 + k / camera.fps
            wait = slot - time.perf_counter()
            if wait > 0:
                time.sleep(wait)  # pacing a real-time stream, not synchronisation
            late = max(late, time.perf_counter() - slot)
            camera.push(k, depth, color)
    finally:
        for sensor in sensors:
            for step in (sensor.stop, sensor.close):
                try:
                    step()
                except RuntimeError:
                    pass
    return late


def synthesise_recording(
    scene: CellScene, path: str | Path, duration_s: float, arm_joints=None, *, serial: str = SERIAL
) -> SynthesisedRecording:
    """Render ``duration_s`` of ``scene`` and write it as a RealSense recording at ``path`` (.db3).

    Takes ``duration_s`` of wall time (plus rendering): the recording is written in real time.
    The file appears complete or not at all (written beside it, then renamed).
    """
    path = Path(path)
    if path.suffix.lower() != ".db3":
        raise DrapecellError(f"{path}: a RealSense recording is written as .db3")
    if not path.parent.is_dir():
        raise DrapecellError(f"{path}: no folder {path.parent}")
    if path.exists():
        raise DrapecellError(f"{path}: exists; remove it or write the recording under another name")
    if not float(scene.fps).is_integer() or scene.fps <= 0:
        raise DrapecellError(f"camera scene fps {scene.fps}: a RealSense stream runs at a whole number of frames per second")
    if not duration_s > 0:
        raise DrapecellError(f"recording length {duration_s} s: must be positive")
    fps = int(scene.fps)
    count = max(1, round(duration_s * fps))
    renderer = scene.renderer()
    frames = render_frames(scene, count, arm_joints, renderer)
    di, ci = renderer.depth_intrinsics, renderer.color_intrinsics
    camera = SoftwareRealSense(
        di,
        ci,
        renderer.T_depth_color,
        fps,
        depth_scale=renderer.depth_scale,
        serial=serial,
        name=NAME.replace("software device", "synthesised"),
    )
    partial = path.with_name(f".{path.stem}.partial{path.suffix}")
    partial.unlink(missing_ok=True)
    try:
        late = _record(camera, partial, frames)
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)
    return SynthesisedRecording(path, count, fps, di.width, di.height, count / fps, pose_option(renderer.T_world_camera), serial, late)
