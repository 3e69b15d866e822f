"""A grid whose controller stops confirming what it was sent (its status unanswered while the
socket stays up): the grid node waits for the trajectory's end a bounded time, then fails it with
the reason, latches a protective stop, and takes a reset only once the device confirms again."""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from drapecell.core.cell import Cell
from drapecell.core.cell_grid import grid_message
from drapecell.core.errors import DriverError
from drapecell.core.limits import GRID_CONFIRM_TIMEOUT_S, GRID_CONTROL_RATE_HZ
from drapecell.core.skill import Control, Status
from drapecell.drivers.grid.node import GridNode
from drapecell.drivers.grid.sim import SimGrid

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat

from .conftest import GridWatch, strokes_between

pytestmark = pytest.mark.integration
DT_S = 0.01


class UnconfirmingGrid(SimGrid):
    """The sim grid's physics behind a controller that applies every frame but confirms none of
    them while ``answering`` is False (as a fieldbus backend's ``mark``/``reached``)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.answering = False
        self._handed = 0

    def mark(self) -> int:
        self._handed += 1
        return self._handed

    def reached(self, mark: int) -> bool:
        return self.answering


def _move(model, start: np.ndarray, goal: np.ndarray):
    limits = model.limits()
    stroke = strokes_between(model, start, goal, DT_S)
    return grid_message(
        f"g{time.monotonic_ns()}",
        model.rows,
        model.cols,
        DT_S,
        stroke,
        [],
        limits.max_velocity,
        limits.max_acceleration,
        limits.max_jerk,
    )


@pytest.fixture
def unconfirming(bus, grid_model):
    backend = UnconfirmingGrid(grid_model, 1.0 / GRID_CONTROL_RATE_HZ)
    node = GridNode(bus, "sim", "grid", backend, grid_model, safety_timeout_s=TEST_SAFETY_TIMEOUT_S)
    heartbeat = Heartbeat(bus)
    watch = GridWatch(bus, "sim", "grid")
    node.start()
    cell = Cell(bus, "sim")
    try:
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        yield node, backend, cell, watch
    finally:
        node.shutdown()
        cell.close()
        watch.close()
        heartbeat.close()


def test_an_unconfirmed_end_fails_the_trajectory_latches_and_resets_only_once_confirmed(unconfirming, grid_model):
    node, backend, cell, watch = unconfirming
    grid = cell.grid("grid")
    start = np.asarray(watch.latest().stroke)
    message = _move(grid_model, start, start + 0.02)
    duration_s = (len(message.stroke) - 1) * DT_S
    began = time.monotonic()
    pool = ThreadPoolExecutor(1)  # a node that waits forever fails the test (its shutdown ends the wait)
    try:
        outcome = pool.submit(grid.execute, message, Control()).result(timeout=duration_s + node.confirm_timeout_s + 5.0)
    finally:
        pool.shutdown(wait=False)
    took = time.monotonic() - began
    assert outcome.status is Status.FAILED, outcome
    assert "did not confirm its last frame and valves" in outcome.reason
    assert took >= duration_s + node.confirm_timeout_s - 0.05  # it waited the whole bound, no less
    latched = watch.wait(lambda s: s.mode == "protective_stop", what="the latched stop")
    assert "did not confirm" in latched.reason and latched.trajectory_id is None
    assert np.allclose(latched.stroke, message.stroke[-1], atol=2e-4)  # held where it was last told
    assert np.allclose(latched.velocity, 0.0, atol=1e-3)

    back = _move(grid_model, np.asarray(latched.stroke), start)
    with pytest.raises(DriverError, match="protective stop latched"):
        grid.send(back)
    with pytest.raises(DriverError, match="cause persists: the grid has still not confirmed"):
        grid.reset()

    backend.answering = True  # the controller answers again
    grid.reset()
    again = grid.execute(back, Control())
    assert again.status is Status.SUCCEEDED, again
    assert watch.wait(lambda s: s.mode == "idle", what="idle").reason == ""


def test_the_modbus_backend_bounds_its_confirmation_by_its_own_request_timeout(grid_model):
    """A slow link must not fail a trajectory its own request timeouts would pass: the Modbus
    backend's bound is two rounds of its requests at their timeout, never under the default."""
    from drapecell.core.bus import free_port
    from drapecell.drivers.grid.modbus import ModbusGrid, ModbusGridOptions
    from drapecell.drivers.grid.modbus_plc import SimulatedGridController

    port = free_port()
    controller = SimulatedGridController(grid_model, port=port).start()
    try:
        bounds = {}
        for timeout_s in (0.01, 1.0):
            link = ModbusGrid(grid_model, ModbusGridOptions(port=port, timeout_s=timeout_s), 1.0 / GRID_CONTROL_RATE_HZ)
            try:
                bounds[timeout_s] = link.confirm_timeout_s
            finally:
                link.close()
    finally:
        controller.stop()
    assert bounds[0.01] == pytest.approx(GRID_CONFIRM_TIMEOUT_S)  # the floor
    assert bounds[1.0] >= 2 * 5 * 1.0  # valves, frame, head, actuators, fault text: twice
