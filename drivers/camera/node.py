"""The camera driver's protocol side: ``info`` queryable, ``rgbd`` stream, liveliness.

Backend-independent: it publishes whatever a ``source`` returns — an object with ``info()``
(a ``CameraInfo``) and ``capture(t) -> (colour, depth)`` or ``(colour, depth, header fields)``
already aligned (colour to depth), or None when a live source had no frame yet. One thread
captures at the nominal rate, or as fast as the source allows when it is slower; a source with
``paced_by_device`` (a live camera, whose ``capture`` waits for the device) sets the pace
itself. It never blocks a zenoh callback.
"""

from __future__ import annotations

import threading
import time

from drapecell.core.bus import Bus
from drapecell.core.messages import Ack, CameraInfo, RgbdFrame, alive_key, device_key, encode_rgbd


class CameraNode:
    def __init__(self, bus: Bus, cell: str, name: str, source) -> None:
        self.bus, self.cell, self.name, self.source = bus, cell, name, source
        self._info: CameraInfo = source.info()
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._handles: list = []
        self.frame_times_s: list[float] = []

    def _key(self, leaf: str) -> str:
        return device_key(self.cell, "camera", self.name, leaf)

    def _on_info(self, _payload: bytes) -> CameraInfo | Ack:
        return self._info.model_copy(update={"t": time.time()})

    def start(self) -> None:
        self._handles = [self.bus.serve(self._key("info"), self._on_info)]
        self._thread = threading.Thread(target=self._loop, name=f"camera-{self.name}", daemon=True)
        self._thread.start()
        self._handles.append(self.bus.token(alive_key(self.cell, "camera", self.name)))

    def _loop(self) -> None:
        period = 1.0 / self._info.fps
        key = self._key("rgbd")
        t0 = time.monotonic()
        next_at = t0
        while not self._stop.is_set():
            started = time.monotonic()
            captured = self.source.capture(started - t0)
            if captured is None:  # a live source that had no frame yet
                continue
            color, depth, fields = captured if len(captured) == 3 else (*captured, {})
            self._seq += 1
            header = RgbdFrame(
                seq=self._seq,
                width=self._info.width,
                height=self._info.height,
                depth_scale=self._info.depth_scale,
                intrinsics=self._info.intrinsics,
                T_world_camera=self._info.T_world_camera,
                **fields,
            )
            self.bus.put(key, encode_rgbd(header, color, depth))
            self.frame_times_s.append(time.monotonic() - started)
            if getattr(self.source, "paced_by_device", False):
                continue  # capture waited for the device's next frame
            next_at = max(next_at + period, time.monotonic())
            self._stop.wait(max(0.0, next_at - time.monotonic()))

    def shutdown(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for handle in reversed(self._handles):
            handle.close()
