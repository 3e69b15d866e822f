"""The Modbus grid backend beyond the grid driver's shared tests (tests/grid/test_grid_driver.py
runs those on it too): the register map's encoding, the controller's own watchdog when the driver
dies, a lost link, and a controller that is not the grid the driver was started for.

The controller is pymodbus's own Modbus TCP server with the sim grid's physics behind it
(``drivers/grid/modbus_plc.py``), on 127.0.0.1 at a port free at test time."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from drapecell.core.bus import free_port
from drapecell.core.cell import Cell
from drapecell.core.draping.grid_model import GridModel
from drapecell.core.errors import DriverError
from drapecell.core.messages import alive_key
from drapecell.core.skill import Control, Status
from drapecell.drivers.grid import modbus as m
from drapecell.drivers.grid.modbus import ModbusGrid, ModbusGridOptions
from drapecell.drivers.grid.modbus_plc import SimulatedGridController, hermite5

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat, start_process, stop_process
from grid.conftest import COLS, ROWS, GridWatch, strokes_between
from grid.test_grid_driver import message_for

MODEL = GridModel(rows=ROWS, cols=COLS)


@given(st.lists(st.floats(-0.3, 0.3), min_size=1, max_size=40))
def test_values_survive_the_registers_to_half_an_lsb_and_saturate_outside_the_range(values):
    for lsb in (m.STROKE_LSB_M, m.VELOCITY_LSB_M_S, m.ACCELERATION_LSB_M_S2):
        back = m.from_registers(m.to_registers(values, lsb), lsb)
        limit = 32767 * lsb
        clipped = np.clip(values, -32768 * lsb, limit)
        assert np.all(np.abs(back - clipped) <= lsb / 2 + 1e-12)
        assert all(0 <= r <= 0xFFFF for r in m.to_registers(values, lsb))


@given(st.lists(st.booleans(), min_size=1, max_size=m.MAX_CUPS), st.text(st.characters(min_codepoint=32, max_codepoint=126), max_size=128))
def test_valve_bits_and_fault_text_round_trip(bits, text):
    assert m.unpack_bits(m.pack_bits(bits), len(bits)).tolist() == bits
    assert m.registers_to_text(m.text_to_registers(text)) == text
    assert len(m.text_to_registers(text)) == m.FAULT_TEXT_REGISTERS


def test_a_controller_fault_reaches_the_driver_in_the_controllers_words_and_reset_clears_it():
    port = free_port()
    with SimulatedGridController(MODEL, port=port):
        grid = ModbusGrid(MODEL, ModbusGridOptions(port=port, timeout_s=1.0), 0.004)
        try:
            zeros = np.zeros(MODEL.size)
            grid.servo(zeros, zeros, zeros)
            assert grid.flush() and grid.fault == ""
            jump = zeros.copy()
            jump[5] = 0.02  # 20 mm from where it stands: a following error
            grid.servo(jump, zeros, zeros)
            assert grid.flush() and grid.fault == f"following error 20.0 mm on {MODEL.label(5)}"
            grid.set_suction([0, 3], True)
            grid.servo(zeros, zeros, zeros)
            assert grid.flush() and grid.suction[[0, 3]].all() and not grid.suction[[1, 2]].any()
            assert grid.clear_fault() and grid.fault == ""
        finally:
            grid.close()


@settings(deadline=None, max_examples=50)  # a loaded shared machine: no per-example deadline
@given(
    st.lists(st.floats(-1.0, 1.0), min_size=18, max_size=18),
    st.integers(1, 60),
    st.sampled_from([0.001, 0.004, 0.008]),
)
def test_the_controllers_interpolation_reproduces_a_quintic_across_a_replaced_frame(c, k, period):
    coeffs = np.asarray(c).reshape(6, 3)  # three actuators, each a quintic in time

    def at(t):
        return (
            sum(coeffs[n] * t**n for n in range(6)),
            sum(n * coeffs[n] * t ** (n - 1) for n in range(1, 6)),
            sum(n * (n - 1) * coeffs[n] * t ** (n - 2) for n in range(2, 6)),
        )

    steps = hermite5(at(0.0), at(k * period), k, period)
    assert len(steps) == k
    for i, (s, ds, dds) in enumerate(steps, start=1):
        s_true, ds_true, dds_true = at(i * period)
        assert np.allclose(s, s_true, atol=1e-9) and np.allclose(ds, ds_true, atol=1e-7) and np.allclose(dds, dds_true, atol=1e-4)


def test_frames_every_few_periods_follow_the_reference_as_closely_as_one_a_period_and_a_mark_sends_the_last():
    """A 3 × 4 grid moved 60 mm by a jerk-limited profile at 250 Hz, frames at 62.5 Hz: the
    controller applies a quarter of the periods as frames, interpolates the rest, and follows
    within 0.1 mm of what the same controller does with a frame every period."""
    model_limits = MODEL.limits()
    start, goal = np.zeros(MODEL.size), np.full(MODEL.size, 0.06)
    stroke = strokes_between(MODEL, start, goal, dt=0.004)
    velocity = np.gradient(stroke, 0.004, axis=0)
    acceleration = np.gradient(velocity, 0.004, axis=0)
    assert np.max(np.abs(velocity)) <= model_limits.max_velocity.max() * 1.01
    worst = {}
    for frame_hz in (None, 62.5):
        port = free_port()
        with SimulatedGridController(MODEL, port=port) as controller:
            grid = ModbusGrid(MODEL, ModbusGridOptions(port=port, timeout_s=1.0, watchdog_s=5.0, frame_hz=frame_hz), 0.004)
            try:
                for i in range(len(stroke)):
                    grid.servo(stroke[i], velocity[i], acceleration[i])
                    assert grid.flush() and grid.fault == "", grid.fault  # in step with the link: no frame replaced
                mark = grid.mark()
                assert grid.flush() and grid.reached(mark)
                with controller.lock:
                    assert controller.frame == len(stroke)  # the last period's reference was sent
                    assert np.allclose(controller.grid.s, goal, atol=3e-4)
                    applied, errors = controller.frames_applied, np.asarray(controller.following_error_m)
            finally:
                grid.close()
        expected = len(stroke) if frame_hz is None else -(-len(stroke) // 4)
        assert abs(applied - expected) <= 1, (frame_hz, applied, expected)
        worst[frame_hz] = errors.max()
    assert worst[62.5] <= worst[None] + 1e-4, worst


@pytest.fixture
def modbus_driver(bus, tmp_path):
    port = free_port()
    controller = SimulatedGridController(MODEL, port=port).start()
    heartbeat = Heartbeat(bus)
    process = start_process(
        [
            "driver",
            "grid",
            "--backend",
            "modbus",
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
            "--option",
            f"port={port}",
            "--option",
            "watchdog_s=0.5",
            "--option",
            "timeout_s=1.0",
            "--connect",
            bus.listen_endpoints()[0],
        ],
        tmp_path / "grid.log",
    )
    cell = Cell(bus, "sim")
    watch = GridWatch(bus, "sim", "grid")
    try:
        cell.wait_alive(
            [alive_key("sim", "grid", "grid")], 90.0, lambda: "" if process.poll() is None else (tmp_path / "grid.log").read_text()
        )
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        yield cell, watch, controller, process, port
    finally:
        stop_process(process)
        watch.close()
        heartbeat.close()
        cell.close()
        controller.stop()


def test_the_controller_brakes_on_its_own_when_the_driver_dies_and_keeps_the_valves(modbus_driver):
    cell, watch, controller, process, _ = modbus_driver
    start = np.asarray(watch.latest().stroke)
    message = message_for(MODEL, strokes_between(MODEL, start, start + 0.1), [(0, [1, 2], True)])
    cell.grid("grid").send(message)
    watch.wait(lambda s: s.trajectory_id == message.id and max(s.velocity) > 0.05, what="moving fast")
    os.kill(process.pid, signal.SIGKILL)  # no shutdown, no last frame
    assert controller.tripped.wait(5.0), "the controller's watchdog did not trip"
    with controller.lock:
        s, ds = controller.grid.read()
        assert controller.fault_code == m.FAULT_WATCHDOG and "watchdog" in controller.grid.fault
        assert np.all(ds == 0.0) and np.all(s < start + 0.1 - 1e-3)  # braked where it was, short of the goal
        assert controller.grid.suction[[1, 2]].all()  # a held ply is not dropped
    frames = controller.frames_applied
    process.wait(5.0)
    assert controller.frames_applied == frames


def test_a_lost_link_faults_the_trajectory_and_reset_reconnects(modbus_driver):
    cell, watch, controller, _, port = modbus_driver
    grid = cell.grid("grid")
    start = np.asarray(watch.latest().stroke)
    message = message_for(MODEL, strokes_between(MODEL, start, start + 0.1))
    grid.send(message)
    watch.wait(lambda s: s.trajectory_id == message.id and max(s.velocity) > 0.02, what="moving")
    controller.stop()  # the cable is pulled
    faulted = watch.wait(lambda s: s.mode == "fault", what="fault")
    assert f"grid controller 127.0.0.1:{port}" in faulted.reason and faulted.trajectory_id is None
    assert np.allclose(faulted.velocity, 0.0)
    assert grid.follow(message.id, Control()).status is Status.FAILED
    with pytest.raises(DriverError):
        grid.reset()  # nothing to reconnect to yet
    again = SimulatedGridController(MODEL, port=port).start()  # the cable is back (a fresh controller)
    try:
        grid.reset()
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle after the reset")
    finally:
        again.stop()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--rows", "2"], "drives 3 × 4 cups, the driver was started for 2 × 4 (--rows, --cols)"),
        (["--option", "unit_id=300"], "unit_id: Input should be less than or equal to 255"),
        (["--option", "prot=502"], "prot: unknown option (did you mean 'port'?)"),
    ],
)
def test_a_driver_for_another_grid_or_a_bad_option_is_one_line_and_exit_2(tmp_path, args, message):
    port = free_port()
    with SimulatedGridController(MODEL, port=port):
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "drapecell.core.cli",
                "driver",
                "grid",
                "--backend",
                "modbus",
                "--rows",
                str(ROWS),
                "--cols",
                str(COLS),
                "--option",
                f"port={port}",
                *args,
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert result.returncode == 2, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr


def test_no_controller_at_the_address_is_one_line_and_exit_2():
    result = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "driver", "grid", "--backend", "modbus", "--option", f"port={free_port()}"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "cannot connect" in result.stderr and "Traceback" not in result.stderr
