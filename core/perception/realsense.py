"""RealSense recordings read through pyrealsense2 playback, as frames the preprocessing takes.

A recording (``.db3``, ROS 2; old ROS 1 ``.bag`` files also load) is played back without real
time, so every frame comes out however slow the consumer is. Frames are read from the playback
device's sensors, not through ``rs.pipeline``. Measured with pyrealsense2 2.59.1 on synthesised
recordings: a pipeline in non-real-time playback lost the first framesets (all of them when the
frames were recorded within a millisecond); starting the sensors one after another lost the
second stream's first frames unless playback is paused until every sensor runs; and a frame
callback that blocks held the last frame back for 10 s. So the callbacks only append to a buffer,
and the consumer pauses playback while the buffer is full. Depth and colour are paired by
timestamp (within half a frame period).

Each :class:`RsFrame` carries what :func:`~drapecell.core.perception.cloud.rgbd_to_cloud` takes
for the simulator's frames: raw depth [units] with its scale, the colour camera's own image,
both cameras' intrinsics and ``T_depth_color`` from the recording's extrinsics. Colour is aligned
to depth by the same code that aligns the simulated D455 (``align.align_color_to_depth``), so a
real recording and a rendered one go through identical preprocessing. Lens distortion is not
applied (the project's pinhole ``Intrinsics`` has none; RealSense depth streams are rectified):
each stream's distortion model and coefficients are reported in :class:`StreamInfo`, so a colour
stream with a large distortion can be noticed.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Self

import numpy as np

from ..errors import DrapecellError
from .camera_model import Intrinsics
from .cloud import Box, rgbd_to_cloud

SUFFIXES = (".db3", ".bag")
STALL_TIMEOUT_S = 10.0  # no frame and no end of playback for this long: the reader gives up
_HIGH_WATER, _LOW_WATER = 16, 4  # frames buffered before playback is paused / resumed (bounds memory)
_COLOR_FORMATS = ("rgb8", "bgr8", "rgba8", "bgra8")


class RecordingError(DrapecellError):
    """A file that cannot be read as a RealSense recording; the message names the file and the fix."""


@dataclass(frozen=True)
class StreamInfo:
    """One recorded video stream."""

    format: str  # z16, rgb8, ...
    fps: float  # [1/s]
    intrinsics: Intrinsics
    distortion: str  # the RealSense model name, e.g. none, inverse_brown_conrady
    coeffs: tuple[float, ...]


@dataclass(frozen=True)
class RecordingInfo:
    """What a recording holds, read before any frame is played."""

    path: str
    device: str  # name and serial number as recorded
    depth: StreamInfo
    color: StreamInfo
    depth_scale: float  # [m] per depth unit
    T_depth_color: np.ndarray = field(repr=False)  # 4 × 4: the colour camera's pose in the depth camera frame
    duration_s: float = 0.0


@dataclass
class RsFrame:
    """A depth frame and the colour frame taken with it."""

    index: int  # 0, 1, ... in playback order of the pairs
    t_s: float  # [s] since the first depth frame (device clock)
    timestamp_ms: float  # the depth frame's device timestamp as recorded
    depth: np.ndarray  # H × W uint16 [units], 0 = no depth
    color: np.ndarray  # Hc × Wc × 3 uint8 RGB, in the colour camera
    depth_scale: float  # [m] per depth unit

    @property
    def depth_m(self) -> np.ndarray:
        """Depth [m], NaN where the camera returned nothing."""
        z = self.depth.astype(np.float32) * np.float32(self.depth_scale)
        z[self.depth == 0] = np.nan
        return z


def _import_rs():
    try:
        import pyrealsense2 as rs
    except ImportError as exc:  # pragma: no cover - a pinned dependency
        raise RecordingError("pyrealsense2 is not installed: .venv/bin/pip install pyrealsense2==2.59.1.11053") from exc
    return rs


def _check_path(path: Path) -> None:
    if not path.exists():
        raise RecordingError(f"{path}: no such file")
    if not path.is_file():
        raise RecordingError(f"{path}: not a file (a RealSense recording is one .db3 file)")
    if path.suffix.lower() not in SUFFIXES:
        raise RecordingError(
            f"{path}: not a RealSense recording by its extension {path.suffix or '(none)'!r}; "
            "recordings are .db3 (ROS 2), or .bag (ROS 1) from older SDKs"
        )


def _intrinsics(profile) -> tuple[Intrinsics, str, tuple[float, ...]]:
    i = profile.as_video_stream_profile().get_intrinsics()
    return (
        Intrinsics(int(i.width), int(i.height), float(i.fx), float(i.fy), float(i.ppx), float(i.ppy)),
        str(i.model).split(".")[-1],
        tuple(float(c) for c in i.coeffs),
    )


def _stream(profile, fmt: str) -> StreamInfo:
    intr, model, coeffs = _intrinsics(profile)
    return StreamInfo(fmt, float(profile.fps()), intr, model, coeffs)


def _pose_from_extrinsics(e) -> np.ndarray:
    """RealSense extrinsics from A to B (``p_B = R p_A + t``, R column-major) → T_B_A."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(e.rotation, dtype=float).reshape(3, 3).T
    T[:3, 3] = e.translation
    return T


def _to_rgb(data: np.ndarray, fmt: str) -> np.ndarray:
    if fmt == "rgb8":
        return data
    if fmt == "bgr8":
        return data[..., ::-1]
    if fmt == "rgba8":
        return data[..., :3]
    return data[..., 2::-1]  # bgra8


class RealSenseRecording:
    """An open recording: :attr:`info`, then :meth:`frames` once (playback runs forward only).

    Use it as a context manager, or call :meth:`close`; :func:`open_recording` makes one.
    """

    def __init__(
        self, path: Path, device, info: RecordingInfo, depth_sensor, color_sensor, depth_profile, color_profile, one_sensor: bool = False
    ) -> None:
        self.path, self.info = path, info
        self._device, self._playback = device, device.as_playback()
        self._rs = _import_rs()
        # one sensor may carry both streams (then it opens both profiles at once)
        if one_sensor:
            self._sensors = [(depth_sensor, [depth_profile, color_profile])]
        else:
            self._sensors = [(depth_sensor, [depth_profile]), (color_sensor, [color_profile])]
        self._buffer: deque = deque()  # (kind, timestamp [ms], image) as played; None marks the end
        self._ready = threading.Condition()
        self._closing = False
        self._ended = False  # the end marker was queued: every played frame is in the buffer before it
        self._started = False
        self._paused = False  # paused by the consumer for flow control
        self.unpaired = 0  # frames of either stream played without a partner within half a period

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # Playback calls these on librealsense's threads. They must never block: measured with 2.59.1,
    # a frame callback that waits (on a full queue, say) can hold the recording's last frame back
    # until a 10 s internal timeout at the end of the file. Flow control is done instead by the
    # consumer pausing playback while the buffer is full (see frames()).
    def _on_frame(self, frame) -> None:
        kind = "depth" if frame.profile.stream_type() == self._rs.stream.depth else "color"
        data = np.array(frame.as_video_frame().get_data(), copy=True)
        with self._ready:
            if not self._closing:
                self._buffer.append((kind, float(frame.get_timestamp()), data))
                self._ready.notify()

    def _on_status(self, status) -> None:
        if status == self._rs.playback_status.stopped:
            # stopping a sensor waits for its callbacks, so it cannot run on the reading thread
            threading.Thread(target=self._stop_sensors, name="realsense-stop", daemon=True).start()

    def _stop_sensors(self) -> None:
        for sensor, _ in self._sensors:
            try:
                sensor.stop()
            except RuntimeError:  # already stopped
                pass
        with self._ready:
            if not self._ended:
                self._ended = True
                self._buffer.append(None)
                self._ready.notify()

    def _next(self):
        """The next played item, pausing playback while the buffer holds more than _HIGH_WATER
        frames and resuming below _LOW_WATER, so a slow consumer bounds memory, not the recording."""
        with self._ready:
            if not self._ready.wait_for(lambda: self._buffer, timeout=STALL_TIMEOUT_S):
                raise RecordingError(f"{self.path}: playback stalled (no frame for {STALL_TIMEOUT_S:.0f} s)")
            item = self._buffer.popleft()
            size, ended = len(self._buffer), self._ended
        if not ended:
            if not self._paused and size >= _HIGH_WATER:
                self._playback.pause()
                self._paused = True
            elif self._paused and size <= _LOW_WATER:
                self._playback.resume()
                self._paused = False
        return item

    def frames(self) -> Iterator[RsFrame]:
        """Every depth frame paired with its colour frame, in order; blocks while playback decodes."""
        if self._started:
            raise RecordingError(f"{self.path}: frames() was already called (playback only runs forward)")
        self._started = True
        self._playback.set_real_time(False)
        self._playback.set_status_changed_callback(self._on_status)
        self._playback.pause()  # until both sensors run, or the second loses its first frames
        for sensor, profiles in self._sensors:
            sensor.open(profiles)
            sensor.start(self._on_frame)
        self._playback.resume()
        color_fmt = self.info.color.format
        tol_ms = 500.0 / max(self.info.depth.fps, 1.0)
        pending: dict[str, deque] = {"depth": deque(), "color": deque()}
        t0_ms: float | None = None
        index = 0
        while (item := self._next()) is not None:
            kind, ts, data = item
            pending[kind].append((ts, data))
            while pending["depth"] and pending["color"]:
                (td, depth), (tc, color) = pending["depth"][0], pending["color"][0]
                if abs(td - tc) > tol_ms:
                    pending["depth" if td < tc else "color"].popleft()
                    self.unpaired += 1
                    continue
                pending["depth"].popleft()
                pending["color"].popleft()
                t0_ms = td if t0_ms is None else t0_ms
                yield RsFrame(index, (td - t0_ms) / 1000.0, td, depth, _to_rgb(color, color_fmt), self.info.depth_scale)
                index += 1
        self.unpaired += len(pending["depth"]) + len(pending["color"])

    def cloud(self, frame: RsFrame, T_world_camera: np.ndarray, box: Box | None = None) -> np.ndarray:
        """N × 6 cloud (world XYZ [m], RGB 0..1) of one frame, by the simulator's preprocessing.

        ``T_world_camera`` is the depth camera's pose in the world (the mould frame for the dataset).
        """
        cloud, _ = rgbd_to_cloud(
            frame.depth,
            frame.color,
            self.info.depth.intrinsics,
            self.info.color.intrinsics,
            self.info.T_depth_color,
            T_world_camera,
            frame.depth_scale,
            box,
        )
        return cloud

    def close(self) -> None:
        """Stop playback and release the file; safe to call twice and mid-way through ``frames``."""
        with self._ready:
            if self._closing:
                return
            self._closing = True
        if self._started:
            if self._paused:
                self._playback.resume()
            self._stop_sensors()
            for sensor, _ in self._sensors:
                try:
                    sensor.close()
                except RuntimeError:
                    pass
        self._buffer.clear()
        self._device = self._playback = None  # a playback device left alive keeps the file open
        self._sensors = []


def load_playback_device(path: Path):
    """The SDK's playback device on the recording at ``path``; :class:`RecordingError` naming the
    file and the fix when it is missing or not a recording."""
    _check_path(path)
    rs = _import_rs()
    try:
        return rs.context().load_device(str(path))
    except RuntimeError as exc:
        hint = ""
        if path.suffix.lower() == ".bag":
            hint = "; if it is an old ROS 1 recording, convert it once with pyrealsense2.context().convert_bag_to_db3(BAG, DB3)"
        raise RecordingError(f"{path}: not a RealSense recording ({str(exc).splitlines()[0]}){hint}") from exc


def open_recording(path: str | Path) -> RealSenseRecording:
    """Open a recording and read its streams; raises :class:`RecordingError` with the fix on a bad file.

    The first depth stream (z16) and the first colour stream (rgb8, bgr8, rgba8 or bgra8) are read.
    """
    path = Path(path)
    rs = _import_rs()
    device = load_playback_device(path)
    depth = color = None
    for k, sensor in enumerate(device.query_sensors()):
        for profile in sensor.get_stream_profiles():
            fmt = str(profile.format()).split(".")[-1]
            if depth is None and profile.stream_type() == rs.stream.depth and fmt == "z16":
                depth = (sensor, profile, fmt, k)
            elif color is None and profile.stream_type() == rs.stream.color and fmt in _COLOR_FORMATS:
                color = (sensor, profile, fmt, k)
    found = (
        ", ".join(
            sorted({f"{p.stream_name()} {str(p.format()).split('.')[-1]}" for s in device.query_sensors() for p in s.get_stream_profiles()})
        )
        or "none"
    )
    if depth is None:
        raise RecordingError(f"{path}: the recording has no depth stream (z16); its streams: {found}")
    if color is None:
        raise RecordingError(f"{path}: the recording has no colour stream ({', '.join(_COLOR_FORMATS)}); its streams: {found}")
    try:
        e = depth[1].get_extrinsics_to(color[1])
    except RuntimeError as exc:
        raise RecordingError(f"{path}: the recording has no depth-to-colour extrinsics, so colour cannot be aligned to depth") from exc
    T_color_depth = _pose_from_extrinsics(e)
    try:
        scale = float(depth[0].as_depth_sensor().get_depth_scale())
    except RuntimeError as exc:
        raise RecordingError(f"{path}: the depth sensor recorded no depth units (option depth_units)") from exc

    device_name = (
        " ".join(device.get_info(k) for k in (rs.camera_info.name, rs.camera_info.serial_number) if device.supports(k)) or "unnamed device"
    )
    info = RecordingInfo(
        str(path),
        device_name,
        _stream(depth[1], depth[2]),
        _stream(color[1], color[2]),
        scale,
        np.linalg.inv(T_color_depth),
        device.as_playback().get_duration().total_seconds(),
    )
    return RealSenseRecording(path, device, info, depth[0], color[0], depth[1], color[1], depth[3] == color[3])
