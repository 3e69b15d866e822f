"""A live Intel RealSense (D4xx) as a camera driver: depth and colour at the configured mode,
undistorted, aligned by the project's own code, with the device's intrinsics and serial.

Streaming: the depth and colour sensors are opened at the mode asked for and started into one
``rs.syncer``, which pairs their frames by timestamp; ``capture`` waits for the next pair, so the
device sets the frame rate (``paced_by_device``). This is what ``rs.pipeline`` does inside, done
by hand for two reasons: the same code then streams a ``rs.software_device`` (with pyrealsense2
2.59.1 a software device added to a context is gone from it before a pipeline can find it: the
context keeps only a weak reference, and ``query_devices()`` right after ``add_to`` is empty), so
what is tested is what runs on a camera; and a recording (``record`` option) wraps the device in
``rs.recorder`` the same way the recording tests do.

Playback (``playback`` option): instead of a connected camera, the SDK's own playback device on a
recording (what ``record`` wrote on a camera, or a synthesised one, ``perception.rs_synth``) is
opened and streamed the same way, in real time at the recorded pace, so a cell can be rehearsed on
recorded data by the very process that will later run the camera. The recording plays once; at
its end the driver says so and ends, as a camera unplugged would leave the cell: the safety
monitor stops the cell (its person detection falls silent) and a run ends. Its frames carry no
capture time: the recording's clock is not this machine's now.

Each pair: the depth (z16) and colour (rgb8) images are remapped to their pinhole models
(``perception.lens``: the stream's own distortion model and coefficients), then colour is
aligned to depth by ``perception.align`` (its ``ColorLookup``: the alignment of the simulated
D455 and of a recording with the rays precomputed for the fixed pair of imagers), so every
consumer (person detector, dataset) sees the same kind of frame. Frame drops are counted from the
device's depth frame numbers from the first complete pair on (gaps, depth frames that came
without colour, frames the node was too slow to take) and published with each frame, with the
frame number and the device's capture time.
"""

from __future__ import annotations

import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator, model_validator

from drapecell.core.driver_api import BackendOptions, DriverBackend, DriverOptions
from drapecell.core.errors import DrapecellError
from drapecell.core.hookspecs import hookimpl
from drapecell.core.messages import CameraInfo, Intrinsics as WireIntrinsics
from drapecell.core.perception.align import ColorLookup
from drapecell.core.perception.lens import Lens, Undistorter
from drapecell.core.perception.realsense import _intrinsics, _pose_from_extrinsics, _to_rgb, load_playback_device

POLL_S = 0.1  # capture gives the node a chance to stop this often while no frame comes
SYNC_QUEUE = 4  # framesets the syncer holds for a slow consumer before it drops the oldest
_COLOR_FORMATS = ("rgb8", "bgr8", "rgba8", "bgra8")


class RealSenseOptions(BackendOptions):
    pose: str = Field(description="the depth camera's pose in the cell frame: x,y,z [m],roll,pitch,yaw [deg]")
    serial: str | None = Field(default=None, description="the camera's serial number (none: the only one connected)")
    width: int = Field(default=848, gt=0, description="depth and colour width [px]")
    height: int = Field(default=480, gt=0, description="depth and colour height [px]")
    fps: int = Field(default=30, gt=0, description="frames per second")
    color_width: int | None = Field(default=None, gt=0, description="colour width if not the depth's [px]")
    color_height: int | None = Field(default=None, gt=0, description="colour height if not the depth's [px]")
    stall_s: float = Field(default=2.0, gt=0, description="no frame for this long is reported on stderr [s]")
    record: Path | None = Field(default=None, description="also record the streams to this .db3 (drapecell dataset import reads it)")
    playback: Path | None = Field(
        default=None,
        description="stream this recording (.db3, as record writes it) in real time instead of a connected camera, once",
    )

    @field_validator("pose")
    @classmethod
    def _pose_parses(cls, text: str) -> str:
        from drapecell.core.learning.recordings import parse_pose

        try:
            parse_pose(text)
        except DrapecellError as exc:
            raise ValueError(str(exc)) from None
        return text

    @model_validator(mode="after")
    def _playback_alone(self) -> "RealSenseOptions":
        if self.playback is not None and self.record is not None:
            raise ValueError("playback and record together: a played-back recording is already recorded")
        if self.playback is not None and self.serial is not None:
            raise ValueError("playback and serial together: playback streams the recorded device, not a connected one")
        return self


def find_device(rs, serial: str | None):
    """The connected RealSense with ``serial``, or the only one; DrapecellError naming what is there."""
    devices = list(rs.context().query_devices())
    serials = [d.get_info(rs.camera_info.serial_number) for d in devices]
    if serial is not None:
        if serial not in serials:
            raise DrapecellError(f"no RealSense with serial {serial}; connected: {', '.join(serials) or 'none'}")
        return devices[serials.index(serial)]
    if not devices:
        raise DrapecellError(
            "no RealSense camera connected (check the USB 3 cable and udev rules; rs-enumerate-devices lists what librealsense sees)"
        )
    if len(devices) > 1:
        raise DrapecellError(f"{len(devices)} RealSense cameras connected ({', '.join(serials)}): choose one with --option serial=…")
    return devices[0]


def _fmt(profile) -> str:
    return str(profile.format()).split(".")[-1]


def _lens(rs_intr) -> Lens:
    model = str(rs_intr.model).split(".")[-1]
    try:
        return Lens(model, tuple(float(c) for c in rs_intr.coeffs))
    except ValueError as exc:
        raise DrapecellError(f"RealSense stream: {exc}") from exc


class RealSenseCamera:
    """A ``CameraNode`` source on a RealSense device (a camera, or a software device in tests)."""

    paced_by_device = True

    def __init__(
        self, device, settings: RealSenseOptions, name: str, T_world_camera: np.ndarray, on_end: Callable[[], None] | None = None
    ) -> None:
        """``on_end``: called (on the worker thread) once a played-back recording has been streamed
        to its end and every frame was taken."""
        import pyrealsense2 as rs

        self.rs, self.settings, self.name = rs, settings, name
        self.T_world_camera = np.asarray(T_world_camera, dtype=float)
        self._recorder = None
        self._playback = device.as_playback() if device.is_playback() else None
        self.ended = False  # a played-back recording came to its end
        self._end_reported = False
        self._on_end = on_end
        if settings.record is not None:
            settings.record.parent.mkdir(parents=True, exist_ok=True)
            self._recorder = rs.recorder(str(settings.record), device)
            device = self._recorder
        self.device = device
        self.serial = device.get_info(rs.camera_info.serial_number) if device.supports(rs.camera_info.serial_number) else ""
        self.model = device.get_info(rs.camera_info.name) if device.supports(rs.camera_info.name) else "RealSense"
        cw, ch = settings.color_width or settings.width, settings.color_height or settings.height
        depth = color = None
        modes: set[str] = set()
        for sensor in device.query_sensors():
            for profile in sensor.get_stream_profiles():
                if not profile.is_video_stream_profile():
                    continue
                vp = profile.as_video_stream_profile()
                size, fps, fmt = (vp.width(), vp.height()), profile.fps(), _fmt(profile)
                modes.add(f"{profile.stream_name()} {size[0]}x{size[1]} {fmt} @ {fps}")
                if (
                    depth is None
                    and profile.stream_type() == rs.stream.depth
                    and fmt == "z16"
                    and size == (settings.width, settings.height)
                    and fps == settings.fps
                ):
                    depth = (sensor, profile)
                elif (
                    color is None
                    and profile.stream_type() == rs.stream.color
                    and fmt in _COLOR_FORMATS
                    and size == (cw, ch)
                    and fps == settings.fps
                ):
                    color = (sensor, profile)
        if depth is None or color is None:
            missing = "depth z16" if depth is None else "colour rgb8/bgr8"
            raise DrapecellError(
                f"RealSense {self.serial}: no {missing} mode at {settings.width if depth is None else cw}"
                f"x{settings.height if depth is None else ch} @ {settings.fps} fps; its modes: " + "; ".join(sorted(modes))
            )
        self._color_fmt = _fmt(color[1])
        self.depth_intr, _, _ = _intrinsics(depth[1])
        self.color_intr, _, _ = _intrinsics(color[1])
        self.depth_lens = _lens(depth[1].as_video_stream_profile().get_intrinsics())
        self.color_lens = _lens(color[1].as_video_stream_profile().get_intrinsics())
        try:
            self.T_depth_color = np.linalg.inv(_pose_from_extrinsics(depth[1].get_extrinsics_to(color[1])))
        except RuntimeError as exc:
            raise DrapecellError(f"RealSense {self.serial}: no depth-to-colour extrinsics ({exc})") from exc
        self.depth_scale = self._depth_scale(depth[0])
        self._undistort_depth = Undistorter(self.depth_intr, self.depth_lens, nearest=True)
        self._undistort_color = Undistorter(self.color_intr, self.color_lens, nearest=False)
        self._lookup = ColorLookup(self.depth_intr, self.color_intr, self.T_depth_color)
        self.frames = 0  # published pairs
        self._first: int | None = None  # the device number of the first published frame
        self.unpaired_color = 0
        self._last_number: int | None = None
        self._last_frame_at = time.monotonic()
        self._stalled = False
        self._closed = False
        self._syncer = rs.syncer(SYNC_QUEUE)
        if depth[0] == color[0]:
            self._sensors = [(depth[0], [depth[1], color[1]])]
        else:
            self._sensors = [(depth[0], [depth[1]]), (color[0], [color[1]])]
        for sensor, profiles in self._sensors:
            sensor.open(profiles if len(profiles) > 1 else profiles[0])
        self._lock = threading.Lock()
        self._new = threading.Condition(self._lock)
        self._ready: deque = deque(maxlen=2)
        if self._playback is not None:
            # real time, at the recorded pace; paused until every sensor runs, or the second
            # sensor's first frames are lost (as the recording reader found)
            self._playback.set_real_time(True)
            self._playback.set_status_changed_callback(self._on_playback_status)
            self._playback.pause()
        for sensor, _ in self._sensors:
            sensor.start(self._syncer)
        if self._playback is not None:
            self._playback.resume()
        self._worker = threading.Thread(target=self._work, name=f"realsense-{name}", daemon=True)
        self._worker.start()

    def _on_playback_status(self, status) -> None:
        """On librealsense's thread: note the end of the recording (the worker reports it)."""
        if status == self.rs.playback_status.stopped and not self._closed:
            self.ended = True

    def _depth_scale(self, sensor) -> float:
        """[m] per depth unit: the depth sensor's, or its depth_units option (a sensor seen through
        ``rs.recorder`` is not a depth sensor to the SDK, but keeps the option)."""
        rs = self.rs
        try:
            return float(sensor.as_depth_sensor().get_depth_scale())
        except RuntimeError:
            if sensor.supports(rs.option.depth_units):
                return float(sensor.get_option(rs.option.depth_units))
        raise DrapecellError(f"RealSense {self.serial}: its depth sensor reports no depth units")

    def info(self) -> CameraInfo:
        d = self.depth_intr
        lens = "pinhole" if self.color_lens.is_pinhole else f"{self.color_lens.model}, undistorted"
        source = f"; played back from {Path(self._playback.file_name()).name}" if self._playback is not None else ""
        return CameraInfo(
            name=self.name,
            model=f"{self.model} (colour {lens}{source})",
            serial=self.serial,
            width=d.width,
            height=d.height,
            fps=float(self.settings.fps),
            depth_scale=self.depth_scale,
            intrinsics=WireIntrinsics(**d.as_dict()),
            T_world_camera=self.T_world_camera.tolist(),
            depth_noise="a real stereo camera's",
        )

    @property
    def dropped(self) -> int:
        """Device frames numbered since the first published one (up to the newest seen) that were
        not published: gaps in the numbers, depth without colour, frames the node was too slow for."""
        with self._lock:
            if self._first is None or self._last_number is None:
                return 0
            return max(0, self._last_number - self._first + 1 - self.frames)

    def _work(self) -> None:
        """The worker: wait for the next pair, undistort, align, hand it to ``capture``. It runs
        beside the node's thread (which encodes and publishes the previous frame), so a frame
        costs the longer of the two, not their sum; numpy releases the GIL in both."""
        rs = self.rs
        while not self._closed:
            ok, frames = self._syncer.try_wait_for_frames(int(POLL_S * 1000))
            now = time.monotonic()
            if not ok:
                if self.ended:
                    if not self._end_reported and not self._ready:  # every played frame taken
                        self._end_reported = True
                        print(
                            f"camera {self.name}: the recording {self.settings.playback} ended after {self.frames} frames "
                            f"({self.dropped} dropped): the camera driver ends",
                            file=sys.stderr,
                            flush=True,
                        )
                        if self._on_end is not None:
                            self._on_end()
                    continue
                if not self._stalled and now - self._last_frame_at > self.settings.stall_s:
                    self._stalled = True
                    print(
                        f"camera {self.name}: no frame from RealSense {self.serial} for {self.settings.stall_s:.1f} s",
                        file=sys.stderr,
                        flush=True,
                    )
                continue
            depth_frame, color_frame = frames.get_depth_frame(), frames.get_color_frame()
            if not depth_frame:
                self.unpaired_color += 1
                continue
            number = int(depth_frame.get_frame_number())
            with self._lock:
                self._last_number = number if self._last_number is None else max(self._last_number, number)
            if not color_frame:
                continue  # a depth frame without its colour is not published (counted as dropped)
            if self._stalled:
                print(f"camera {self.name}: frames again", file=sys.stderr, flush=True)
            self._last_frame_at, self._stalled = now, False
            domain = depth_frame.get_frame_timestamp_domain()
            t_capture = (
                depth_frame.get_timestamp() / 1000.0
                if domain in (rs.timestamp_domain.system_time, rs.timestamp_domain.global_time) and self._playback is None
                else None
            )
            depth = self._undistort_depth(np.asanyarray(depth_frame.get_data()).copy())
            color = self._undistort_color(np.ascontiguousarray(_to_rgb(np.asanyarray(color_frame.get_data()), self._color_fmt)))
            del frames, depth_frame, color_frame  # back to the SDK's pool
            aligned = self._lookup(depth, color, self.depth_scale)
            with self._lock:
                self._ready.append((aligned, depth, number, t_capture))  # full: the oldest waiting frame goes
                self._new.notify()

    def capture(self, _t: float):
        """The next aligned pair as (colour, depth, header fields), or None after ``POLL_S`` without one."""
        with self._lock:
            if not self._new.wait_for(lambda: self._ready or self._closed, timeout=POLL_S) or not self._ready:
                return None
            aligned, depth, number, t_capture = self._ready.popleft()
            if self._first is None:  # the sensors start one after the other: counting starts here
                self._first = number
            dropped = number - self._first - self.frames  # frames are published in device order
            self.frames += 1
            return aligned, depth, {"frame_number": number, "dropped": dropped, "t_capture": t_capture}

    def close(self) -> None:
        """Stop the sensors (a recording is complete once its recorder is released)."""
        if self._closed:
            return
        with self._lock:
            self._closed = True
            self._new.notify_all()
        self._worker.join(timeout=5.0)
        for sensor, _ in self._sensors:
            for step in (sensor.stop, sensor.close):
                try:
                    step()
                except RuntimeError:
                    pass
        self._sensors, self._syncer = [], None
        self.device = self._recorder = self._playback = None  # a playback device left alive keeps the file open


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    """Run a live RealSense as the camera driver until ``stop`` is set."""
    import pyrealsense2 as rs

    from drapecell.core.learning.recordings import parse_pose

    from .node import CameraNode

    settings: RealSenseOptions = options.backend_options
    T_world_camera = parse_pose(settings.pose)
    device = load_playback_device(settings.playback) if settings.playback is not None else find_device(rs, settings.serial)
    camera = RealSenseCamera(device, settings, options.name, T_world_camera, on_end=stop.set)
    node = CameraNode(bus, options.cell, options.name, camera)
    node.start()
    try:
        stop.wait()
    finally:
        node.shutdown()
        camera.close()


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [
        DriverBackend(
            "camera",
            "realsense",
            serve,
            "a live Intel RealSense D4xx (depth + colour, undistorted and aligned), or a recording played back",
            RealSenseOptions,
        )
    ]
