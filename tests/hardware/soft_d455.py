"""A software D455 fed by the test at its frame rate: the project's ``SoftwareRealSense`` (a
pyrealsense2 ``software_device`` at a D455's mode) with a thread pushing frames. It is not a
mock: the backend opens its sensors, the SDK's syncer pairs its frames, exactly as with a camera
on USB."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from drapecell.core.perception.rs_software import SERIAL, SoftwareRealSense

__all__ = ["SERIAL", "SoftD455"]


class SoftD455(SoftwareRealSense):
    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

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
