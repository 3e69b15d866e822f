"""A simulated grid controller: the register map of ``modbus`` served by pymodbus's own Modbus TCP
server, with the sim grid's actuator physics (``SimGrid``) behind it.

It is what the ``grid/modbus`` backend is tested against where no tool is at hand, and a way to
try the backend: ``python -m drapecell.drivers.grid.modbus_plc --port 1502 --rows 3 --cols 4``.
Like a real controller it checks nothing of the driver's plans; it follows setpoints and faults
(brakes every actuator and latches) on a stroke end, a following error or a stretching
interlink — the sim grid's rules — and on its own watchdog when the frames stop coming.

Timing: it advances its actuators by one control period (``HR_PERIOD_US``) for every period the
frame counter advanced — the periods between two frames (frames sent every few periods, or one
the driver replaced before it was sent) interpolated from both frames' stroke, velocity and
acceleration (``hermite5``) — so it follows the driver's clock as the in-process sim grid does.
A real controller runs its own cycle and plays the same interpolation one frame interval behind;
the map carries velocity and acceleration for that reason. Its watchdog runs on its own clock,
every twentieth of the watchdog time (at least every millisecond).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from drapecell.core.draping.grid_model import GridModel
from drapecell.core.realtime import claim_realtime

from . import modbus as m
from .sim import SimGrid

WATCHDOG_DEFAULT_MS = 100  # until the driver writes HR_WATCHDOG_MS
WATCHDOG_TICK_S = 0.001
FOLLOWING_ERROR_KEPT = 500_000  # periods of following error kept for ``stats`` (33 min at 250 Hz)


def hermite5(start: tuple, end: tuple, k: int, period_s: float) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The references (s, ṡ, s̈) at the ends of the ``k`` control periods of ``period_s`` from
    ``start`` to ``end`` (each a (s, ṡ, s̈) tuple of arrays [m, m/s, m/s²], ``end`` k periods later):
    the quintic that matches stroke, velocity and acceleration at both ends, per actuator. It
    reproduces any motion that is a polynomial of degree ≤ 5 over the gap exactly, so a
    jerk-limited profile's (piecewise cubic) wherever the gap holds no change of its jerk."""
    (s0, v0, a0), (s1, v1, a1) = start, end
    gap = k * period_s
    d, p, q = s1 - s0, v0 * gap, v1 * gap
    b, c = a0 * gap * gap, a1 * gap * gap
    coeffs = (
        s0,
        p,
        0.5 * b,
        10 * d - 6 * p - 4 * q - 1.5 * b + 0.5 * c,
        -15 * d + 8 * p + 7 * q + 1.5 * b - c,
        6 * d - 3 * p - 3 * q - 0.5 * b + 0.5 * c,
    )
    out = []
    for i in range(1, k + 1):
        tau = i / k
        s = sum(cf * tau**n for n, cf in enumerate(coeffs))
        v = sum(n * cf * tau ** (n - 1) for n, cf in enumerate(coeffs) if n >= 1) / gap
        a = sum(n * (n - 1) * cf * tau ** (n - 2) for n, cf in enumerate(coeffs) if n >= 2) / (gap * gap)
        out.append((s, v, a))
    return out


class SimulatedGridController:
    """The controller's state and its Modbus server, on an asyncio loop in a thread of its own."""

    def __init__(self, model: GridModel, host: str = "127.0.0.1", port: int = 1502, unit_id: int = 1) -> None:
        m.check_size(model)
        self.model, self.host, self.port, self.unit_id = model, host, port, unit_id
        self.grid = SimGrid(model, 1e-3 * 8)
        self.fault_code = m.FAULT_NONE
        self.frame = 0
        self.frames_applied = 0
        self.periods_filled = 0  # control periods filled in from the feed-forward (frames the driver replaced)
        self.largest_step = 0  # the largest FRAME step seen (1 = no frame was replaced)
        # per control period of a moving reference while the tool was not faulted: the largest
        # |target - actual stroke| over the actuators as the period began [m] (what a
        # following-error check compares)
        self.following_error_m: deque[float] = deque(maxlen=FOLLOWING_ERROR_KEPT)
        self.faults: list[tuple[float, str]] = []  # (UNIX time, text) of every fault latched
        self.watchdog_s = WATCHDOG_DEFAULT_MS / 1000.0
        self._last_frame_at: float | None = None  # monotonic; None: not armed (no frame since start or reset)
        self._last_targets: tuple | None = None  # (s, ṡ, s̈) of the last applied frame [m, m/s, m/s²]
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.lock = threading.Lock()  # for a test reading the state from another thread
        self.tripped = threading.Event()  # set when the watchdog braked the tool

    # --- what the registers mean (called on the server's loop) -------------------------------
    def _apply_frame(self, holding: list[int]) -> None:
        n = self.model.size
        regs = holding[m.HR_SETPOINTS : m.HR_SETPOINTS + 3 * n]
        period_us = holding[m.HR_PERIOD_US]
        if period_us:
            self.grid.cycle_s = period_us * 1e-6
        end = (
            m.from_registers(regs[0::3], m.STROKE_LSB_M),
            m.from_registers(regs[1::3], m.VELOCITY_LSB_M_S),
            m.from_registers(regs[2::3], m.ACCELERATION_LSB_M_S2),
        )
        frame = holding[m.HR_FRAME]
        # FRAME counts the driver's control periods; a frame the driver replaced before sending
        # shows as a step of k > 1: the k periods are interpolated from the last frame's targets
        # to this one's (stroke, velocity and acceleration at both ends)
        first = self._last_frame_at is None or not self.frame or self._last_targets is None
        k = 1 if first else (frame - self.frame) % 65535
        k = int(np.clip(k, 1, max(1, round(self.watchdog_s / self.grid.cycle_s))))
        steps = [end] if k == 1 else hermite5(self._last_targets, end, k, self.grid.cycle_s)
        with self.lock:
            was = self.grid.fault
            for s, ds, dds in steps:
                target = np.clip(s, 0.0, self.model.stroke_m)  # never outside the stroke
                if not self.grid.fault and np.any(ds != 0.0):  # a moving reference (a hold's error is 0 by then)
                    self.following_error_m.append(float(np.max(np.abs(target - self.grid.s))))
                self.grid.servo(target, ds, dds)
            self._last_targets = end
            self.periods_filled += k - 1
            self.largest_step = max(self.largest_step, k)
            if self.grid.fault and not was:
                self.fault_code = m.FAULT_TOOL
                self.faults.append((time.time(), self.grid.fault))
            self.frame = frame
            self.frames_applied += 1
            self._last_frame_at = time.monotonic()

    def stats(self) -> dict:
        """What the controller saw of the stream (for a benchmark): frames, filled-in periods,
        the following error's percentiles [m] and the latched fault."""
        with self.lock:
            error = np.asarray(self.following_error_m)
            return {
                "frames_applied": self.frames_applied,
                "periods_filled": self.periods_filled,
                "largest_step": self.largest_step,
                "following_error_m": {
                    "p50": float(np.percentile(error, 50)) if error.size else None,
                    "p99": float(np.percentile(error, 99)) if error.size else None,
                    "max": float(error.max()) if error.size else None,
                    "periods": int(error.size),
                },
                "fault": self.grid.fault,
                "faults": [{"t": t, "fault": text} for t, text in self.faults],
            }

    def _reset(self) -> None:
        with self.lock:
            self.grid.clear_fault()
            self.fault_code = m.FAULT_NONE
            self._last_frame_at = None  # armed again by the next frame
        self.tripped.clear()

    def trip_watchdog(self, silent_s: float) -> None:
        with self.lock:
            if self.grid.fault:
                return
            self.grid.fault = f"controller watchdog: no setpoint frame for {silent_s * 1000:.0f} ms, braked"
            s, _ = self.grid.read()
            self.grid.servo(s, np.zeros_like(s), np.zeros_like(s))  # a faulted sim brakes: velocity 0
            self.fault_code = m.FAULT_WATCHDOG
            self.faults.append((time.time(), self.grid.fault))
        self.tripped.set()

    def input_registers(self, first: int = 0, count: int | None = None) -> list[int]:
        """Input registers ``first`` .. ``first + count - 1`` as they stand (all, with the fault
        text, by default); only the parts a read asks for are encoded (a frame reads the head
        after every frame, the actuators once a state period)."""
        count = m.IR_FAULT_TEXT + m.FAULT_TEXT_REGISTERS - first if count is None else count
        with self.lock:
            s, ds = self.grid.read()
            fault, code, frame, valves = self.grid.fault, self.fault_code, self.frame, self.grid.suction.copy()
        if first + count <= m.IR_ACTUATORS:  # the head alone: no actuator values to encode
            s, ds = s[:0], ds[:0]
        regs = [0] * (m.IR_ACTUATORS + 2 * len(s))
        regs[m.IR_MAP_VERSION], regs[m.IR_ROWS], regs[m.IR_COLS] = m.MAP_VERSION, self.model.rows, self.model.cols
        regs[m.IR_STATUS] = (m.STATUS_FAULT if fault else 0) | (m.STATUS_WATCHDOG if code == m.FAULT_WATCHDOG else 0)
        regs[m.IR_FRAME_ECHO], regs[m.IR_FAULT_CODE] = frame, code if fault else m.FAULT_NONE
        regs[m.IR_STROKE_LENGTH] = m.to_registers([self.model.stroke_m], m.STROKE_LSB_M)[0]
        bits = m.pack_bits(valves)
        regs[m.IR_VALVES : m.IR_VALVES + len(bits)] = bits
        regs[m.IR_ACTUATORS :: 2] = m.to_registers(s, m.STROKE_LSB_M)
        regs[m.IR_ACTUATORS + 1 :: 2] = m.to_registers(ds, m.VELOCITY_LSB_M_S)
        if first + count > m.IR_FAULT_TEXT:
            regs += [0] * (m.IR_FAULT_TEXT - len(regs)) + m.text_to_registers(fault)
        return (regs + [0] * max(0, first + count - len(regs)))[first : first + count]

    async def _action(self, function_code: int, start: int, address: int, count: int, registers: list[int], values) -> None:
        """pymodbus calls this before it serves a request; ``registers`` is the addressed block,
        updated in place (reads), ``values`` what a write will store."""
        if function_code == 4:  # read input registers: fill the addressed part of the block
            registers[address - start : address - start + count] = self.input_registers(address, count)
        elif function_code in (6, 16) and values is not None:  # holding registers
            holding = list(registers)
            holding[address - start : address - start + len(values)] = values
            if address <= m.HR_COMMAND < address + len(values) and holding[m.HR_COMMAND] == m.COMMAND_RESET:
                self._reset()
                values[m.HR_COMMAND - address] = 0  # a command reads back 0 once done
            if address <= m.HR_WATCHDOG_MS < address + len(values):
                self.watchdog_s = max(1, holding[m.HR_WATCHDOG_MS]) / 1000.0
            if address == m.HR_FRAME:  # the commit
                self._apply_frame(holding)
        elif function_code in (5, 15) and values is not None:  # valve coils
            cups = list(range(address, address + len(values)))
            with self.lock:
                for cup, on in zip(cups, values):
                    if cup < self.model.size:
                        self.grid.suction[cup] = bool(on)
        return None

    # --- the server ------------------------------------------------------------------------
    def _device(self):
        from pymodbus.simulator import DataType, SimData, SimDevice

        n = self.model.size
        coils = [SimData(0, count=n, values=False, datatype=DataType.BITS)]
        discrete = [SimData(0, count=16, values=False, datatype=DataType.BITS)]  # unused, but a block is required
        holding = [
            SimData(0, count=1 + 3 * n, values=0, datatype=DataType.REGISTERS),
            SimData(m.HR_WATCHDOG_MS, count=3, values=0, datatype=DataType.REGISTERS),
        ]
        inputs = [SimData(0, count=m.IR_FAULT_TEXT + m.FAULT_TEXT_REGISTERS, values=0, datatype=DataType.REGISTERS, readonly=True)]
        return SimDevice(self.unit_id, simdata=(coils, discrete, holding, inputs), action=self._action)

    async def _main(self) -> None:
        from pymodbus.server import ModbusTcpServer

        logging.getLogger("pymodbus").setLevel(logging.WARNING)  # not a line per request, whoever set DEBUG
        try:
            self._server = ModbusTcpServer(self._device(), address=(self.host, self.port))
            await self._server.serve_forever(background=True)
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        while not self._server.serving.done():
            armed = self._last_frame_at
            if armed is not None and not self.grid.fault:
                silent = time.monotonic() - armed
                if silent > self.watchdog_s:
                    self.trip_watchdog(silent)
            await asyncio.sleep(max(WATCHDOG_TICK_S, self.watchdog_s / 20))  # trips within 5 % of its time

    def start(self, timeout_s: float = 10.0) -> "SimulatedGridController":
        def run() -> None:
            self._loop = asyncio.new_event_loop()
            try:
                self._loop.run_until_complete(self._main())
                # requests in flight when the server shut down (a pulled cable): end them, not leave them
                pending = asyncio.all_tasks(self._loop)
                for task in pending:
                    task.cancel()
                if pending:  # gather() of nothing would look for a current loop, which this thread has not
                    self._loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
            finally:
                self._loop.close()

        self._thread = threading.Thread(target=run, name="modbus-grid-controller", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RuntimeError(f"the simulated grid controller did not start on {self.host}:{self.port}")
        if self._error is not None:
            raise RuntimeError(f"the simulated grid controller cannot serve {self.host}:{self.port}: {self._error}")
        return self

    def stop(self) -> None:
        if self._loop is not None and self._server is not None and self._thread is not None and self._thread.is_alive():
            asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop)
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    def __enter__(self) -> "SimulatedGridController":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=1502)
    parser.add_argument("--unit-id", type=int, default=1)
    parser.add_argument("--rows", type=int, default=None)
    parser.add_argument("--cols", type=int, default=None)
    parser.add_argument("--stats", default=None, help="on exit (Ctrl-C or SIGTERM), write what it saw as JSON to this file")
    args = parser.parse_args(argv)
    kwargs = {k: v for k, v in (("rows", args.rows), ("cols", args.cols)) if v is not None}
    # it stands in for a controller with a CPU of its own: like the drivers, it claims real-time
    # scheduling so that a loaded cell PC running both does not starve it of the CPU
    scheduling = claim_realtime()
    controller = SimulatedGridController(GridModel(**kwargs), args.host, args.port, args.unit_id).start()
    print(
        f"simulated grid controller ({controller.model.rows} × {controller.model.cols} cups) on "
        f"{args.host}:{args.port}, unit {args.unit_id}, {scheduling}; Ctrl-C ends it",
        flush=True,
    )
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait()
    except KeyboardInterrupt:
        pass
    finally:
        controller.stop()
        if args.stats:
            Path(args.stats).write_text(json.dumps(controller.stats(), indent=1))


if __name__ == "__main__":
    main()
