"""A software D455: a pyrealsense2 ``software_device`` with a depth and a colour sensor at a
D455's mode, fed frames by the test at its frame rate, stamped on the system clock as a D455
with global time stamps them. It is not a mock: the backend opens its sensors, the SDK's syncer
pairs its frames, exactly as with a camera on USB."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import pyrealsense2 as rs

from drapecell.core.perception.camera_model import Intrinsics
from drapecell.core.perception.lens import Lens

SERIAL = "000000455455"


def _rs_intrinsics(intr: Intrinsics, lens: Lens) -> rs.intrinsics:
    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
    i.model, i.coeffs = getattr(rs.distortion, lens.model), list(lens.coeffs)
    return i


class SoftD455:
    def __init__(
        self,
        depth_intr: Intrinsics,
        color_intr: Intrinsics,
        T_depth_color: np.ndarray,
        fps: int = 30,
        *,
        color_lens: Lens = Lens(),
        depth_scale: float = 0.001,
        serial: str = SERIAL,
    ) -> None:
        self.fps, self.serial = fps, serial
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, "Intel RealSense D455 (software device)")
        self.device.register_info(rs.camera_info.serial_number, serial)
        self._streams = []
        for name, kind, uid, bpp, fmt, intr, lens in (
            ("Stereo Module", rs.stream.depth, 0, 2, rs.format.z16, depth_intr, Lens("brown_conrady")),
            ("RGB Camera", rs.stream.color, 1, 3, rs.format.rgb8, color_intr, color_lens),
        ):
            sensor = self.device.add_sensor(name)
            vs = rs.video_stream()
            vs.type, vs.index, vs.uid, vs.fps, vs.bpp, vs.fmt = kind, 0, uid, fps, bpp, fmt
            vs.width, vs.height, vs.intrinsics = intr.width, intr.height, _rs_intrinsics(intr, lens)
            profile = sensor.add_video_stream(vs)
            if kind == rs.stream.depth:
                sensor.add_read_only_option(rs.option.depth_units, depth_scale)
            self._streams.append((sensor, profile.as_video_stream_profile(), bpp, intr.width))
        T_color_depth = np.linalg.inv(T_depth_color)
        e = rs.extrinsics()
        e.rotation = T_color_depth[:3, :3].T.ravel().tolist()  # column-major
        e.translation = T_color_depth[:3, 3].tolist()
        self._streams[0][1].register_extrinsics_to(self._streams[1][1], e)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.pushed = 0

    def push(self, number: int, depth: np.ndarray, color: np.ndarray, timestamp_ms: float | None = None) -> None:
        ts = time.time() * 1000.0 if timestamp_ms is None else timestamp_ms
        for (sensor, profile, bpp, width), image in zip(self._streams, (depth, color)):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(image)
            f.bpp, f.stride = bpp, bpp * width
            f.timestamp, f.domain, f.frame_number = ts, rs.timestamp_domain.system_time, number
            f.profile = profile
            sensor.on_video_frame(f)
        self.pushed += 1

    def run(
        self, frame: Callable[[int], tuple[np.ndarray, np.ndarray]], count: int | None = None, skip: tuple[int, ...] = ()
    ) -> "SoftD455":
        """Feed ``frame(k)`` at the frame rate from a thread (frame numbers in ``skip`` are not sent)."""

        def loop() -> None:
            t0, k = time.perf_counter(), 0
            while not self._stop.is_set() and (count is None or k < count):
                if k not in skip:
                    self.push(k, *frame(k))
                k += 1
                self._stop.wait(max(0.0, t0 + k / self.fps - time.perf_counter()))

        self._thread = threading.Thread(target=loop, name="soft-d455", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
