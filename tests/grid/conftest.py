"""A real sim grid driver process on the test's loopback session, with a test heartbeat."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from drapecell.core.bus import Bus
from drapecell.core.cell import Cell
from drapecell.core.draping.grid_model import GridModel
from drapecell.core.messages import GridState, alive_key, decode, device_key

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat, start_process, stop_process

ROWS, COLS = 3, 4  # a small grid keeps the messages short; the model is the same at 12 × 10


class GridWatch:
    """Collects a grid's state stream and waits for conditions on it (no sleeps)."""

    def __init__(self, bus: Bus, cell: str, name: str) -> None:
        self.states: list[GridState] = []
        self._cond = threading.Condition()
        self._handle = bus.subscribe(device_key(cell, "grid", name, "state"), self._on)

    def _on(self, _key: str, payload: bytes) -> None:
        state = decode(GridState, payload)
        with self._cond:
            self.states.append(state)
            self._cond.notify_all()

    def wait(self, predicate: Callable[[GridState], bool], timeout_s: float = 10.0, what: str = "") -> GridState:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            start = len(self.states)
            while True:
                for state in self.states[start:]:
                    if predicate(state):
                        return state
                start = len(self.states)
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"timed out waiting for {what}; last state: {self.states[-1] if self.states else None}")
                self._cond.wait(left)

    def latest(self) -> GridState:
        return self.wait(lambda s: True, what="any state")

    def close(self) -> None:
        self._handle.close()


@pytest.fixture
def grid_model() -> GridModel:
    return GridModel(rows=ROWS, cols=COLS)


@pytest.fixture(params=["sim", "modbus"])
def sim_grid(request, bus: Bus, tmp_path: Path):
    """The driver process on either backend: ``sim``, or ``modbus`` against the simulated grid
    controller (pymodbus's server, the sim grid's physics behind it) on a free loopback port."""
    backend_args, controller = ["--backend", request.param], None
    if request.param == "modbus":
        from drapecell.drivers.grid.modbus_plc import SimulatedGridController
        from drapecell.core.bus import free_port

        port = free_port()
        controller = SimulatedGridController(GridModel(rows=ROWS, cols=COLS), port=port).start()
        # a loaded test machine holds processes off the CPU for a while: wider link timeouts than a cell's
        backend_args += [
            "--option",
            "host=127.0.0.1",
            "--option",
            f"port={port}",
            "--option",
            "timeout_s=1.0",
            "--option",
            "watchdog_s=1.0",
        ]
    heartbeat = Heartbeat(bus)
    log = tmp_path / "grid.log"
    process = start_process(
        [
            "driver",
            "grid",
            *backend_args,
            "--name",
            "grid",
            "--cell",
            "sim",
            "--safety-timeout",
            str(TEST_SAFETY_TIMEOUT_S),
            "--rows",
            str(ROWS),
            "--cols",
            str(COLS),
            "--connect",
            bus.listen_endpoints()[0],
        ],
        log,
    )
    cell = Cell(bus, "sim")
    watch = GridWatch(bus, "sim", "grid")
    try:
        cell.wait_alive(
            [alive_key("sim", "grid", "grid")], 30.0, lambda: "" if process.poll() is None else f"driver exited: {log.read_text()}"
        )
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        yield cell, watch, heartbeat, process
    finally:
        stop_process(process)
        watch.close()
        heartbeat.close()
        cell.close()
        if controller is not None:
            controller.stop()


def strokes_between(model: GridModel, start: np.ndarray, goal: np.ndarray, dt: float = 0.01, fraction: float = 1.0):
    """A synchronized ruckig move of every actuator (K × N strokes)."""
    from drapecell.core.motion.joint_moves import state_to_state

    return state_to_state(start, goal, model.limits().scaled(fraction), dt).q
