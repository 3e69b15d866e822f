"""A RealSense made in software: a pyrealsense2 ``software_device`` with a depth and a colour
sensor at one mode, fed frames by the caller.

Everything downstream of it is the SDK's own: the live backend opens its sensors and the SDK's
syncer pairs their frames as with a camera on USB, and ``rs.recorder`` around it writes a
recording the SDK's playback device reads back. The tests stream one into the live backend; the
rehearsal recordings (``rs_synth``) are written through one. A software device lives only in the
process that made it, which is why a recording, not the device, is what crosses to a driver.
"""

from __future__ import annotations

import time

import numpy as np

from .camera_model import Intrinsics
from .lens import Lens

SERIAL = "000000455455"
NAME = "Intel RealSense D455 (software device)"


def rs_intrinsics(intr: Intrinsics, lens: Lens):
    """The project's pinhole intrinsics and a lens as pyrealsense2 describes a stream."""
    import pyrealsense2 as rs

    i = rs.intrinsics()
    i.width, i.height, i.fx, i.fy, i.ppx, i.ppy = intr.width, intr.height, intr.fx, intr.fy, intr.cx, intr.cy
    i.model, i.coeffs = getattr(rs.distortion, lens.model), list(lens.coeffs)
    return i


class SoftwareRealSense:
    """Depth (z16, [units] of ``depth_scale`` m) and colour (rgb8) sensors at ``fps``; the colour
    imager sits at ``T_depth_color`` (its pose in the depth camera frame), as a D4xx reports it."""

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
        name: str = NAME,
    ) -> None:
        import pyrealsense2 as rs

        self.rs, self.fps, self.serial = rs, fps, serial
        self.device = rs.software_device()
        self.device.register_info(rs.camera_info.name, name)
        self.device.register_info(rs.camera_info.serial_number, serial)
        self._streams = []
        for sensor_name, kind, uid, bpp, fmt, intr, lens in (
            ("Stereo Module", rs.stream.depth, 0, 2, rs.format.z16, depth_intr, Lens("brown_conrady")),
            ("RGB Camera", rs.stream.color, 1, 3, rs.format.rgb8, color_intr, color_lens),
        ):
            sensor = self.device.add_sensor(sensor_name)
            vs = rs.video_stream()
            vs.type, vs.index, vs.uid, vs.fps, vs.bpp, vs.fmt = kind, 0, uid, fps, bpp, fmt
            vs.width, vs.height, vs.intrinsics = intr.width, intr.height, rs_intrinsics(intr, lens)
            profile = sensor.add_video_stream(vs)
            if kind == rs.stream.depth:
                sensor.add_read_only_option(rs.option.depth_units, depth_scale)
            self._streams.append((sensor, profile.as_video_stream_profile(), bpp, intr.width))
        T_color_depth = np.linalg.inv(T_depth_color)
        e = rs.extrinsics()
        e.rotation = T_color_depth[:3, :3].T.ravel().tolist()  # column-major
        e.translation = T_color_depth[:3, 3].tolist()
        self._streams[0][1].register_extrinsics_to(self._streams[1][1], e)
        self.pushed = 0

    def push(self, number: int, depth: np.ndarray, color: np.ndarray, timestamp_ms: float | None = None) -> None:
        """One depth frame and its colour frame, numbered ``number`` and stamped on the system
        clock (now unless ``timestamp_ms``), as a D455 with global time stamps them."""
        rs = self.rs
        ts = time.time() * 1000.0 if timestamp_ms is None else timestamp_ms
        for (sensor, profile, bpp, width), image in zip(self._streams, (depth, color)):
            f = rs.software_video_frame()
            f.pixels = np.ascontiguousarray(image)
            f.bpp, f.stride = bpp, bpp * width
            f.timestamp, f.domain, f.frame_number = ts, rs.timestamp_domain.system_time, number
            f.profile = profile
            sensor.on_video_frame(f)
        self.pushed += 1
