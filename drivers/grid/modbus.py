"""The grid tool over Modbus TCP: stroke targets and suction valves through a register map.

A grid tool's actuators and valves hang off a PLC or a motion controller, and the one fieldbus
nearly every such controller speaks without an extra card or licence is Modbus TCP (Siemens,
Beckhoff, Wago, Festo CMMT/CPX and Schneider all serve it on their Ethernet port). So this
backend is a Modbus TCP client (pymodbus) that streams one setpoint frame per control cycle and
reads the actual strokes back; the controller behind it closes the position loops. The register
map — addresses, SI scaling, the watchdog — is specified in ``docs/grid_modbus.md`` and defined
here, once, for both this client and the simulated controller (``modbus_plc``).

Fail-safe: the protocol side (heartbeat loss, safety stops, the latch, reset) is the grid node's,
identical for every backend; this backend adds the controller's own watchdog: every frame bumps
a counter register, and a controller that sees no new frame for ``watchdog_s`` brakes every
actuator and latches a fault by itself, so a dead driver or a cut cable also stops the tool.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pydantic import Field

from drapecell.core.driver_api import BackendOptions, DriverBackend, DriverOptions
from drapecell.core.errors import DrapecellError
from drapecell.core.hookspecs import hookimpl
from drapecell.core.limits import GRID_CONFIRM_TIMEOUT_S, GRID_CONTROL_RATE_HZ, GRID_STATE_RATE_HZ, SAFETY_TIMEOUT_S

from drapecell.core.draping.grid_model import GridModel

MAP_VERSION = 1
MAX_CUPS = 320  # the valve feedback block holds 20 registers of 16 bits

# scaling: every value is a signed 16-bit register (two's complement) times its LSB [SI]
STROKE_LSB_M = 1e-5  # 10 µm: ±327.67 mm
VELOCITY_LSB_M_S = 1e-5  # 10 µm/s: ±0.32767 m/s
ACCELERATION_LSB_M_S2 = 1e-4  # 0.1 mm/s²: ±3.2767 m/s²

# holding registers: driver → controller (FC 16 write, FC 3 read)
HR_FRAME = 0  # control periods 1..65535 (wraps to 1); writing it commits the frame and feeds the watchdog
HR_SETPOINTS = 1  # 1 + 3k, 2 + 3k, 3 + 3k: stroke target, velocity and acceleration feed-forward of actuator k
HR_WATCHDOG_MS = 1000  # no committed frame for this long [ms]: the controller brakes and latches
HR_PERIOD_US = 1001  # the driver's control period [µs]; a frame is the reference for the end of one period
HR_COMMAND = 1002  # write COMMAND_RESET: clear a latched fault if its cause is gone (reads back 0)
COMMAND_RESET = 1
# coils: driver → controller (FC 15 write, FC 1 read): coil k = suction valve of cup k (1 = on)
# input registers: controller → driver (FC 4 read)
IR_MAP_VERSION, IR_ROWS, IR_COLS, IR_STATUS, IR_FRAME_ECHO, IR_FAULT_CODE, IR_STROKE_LENGTH = range(7)
IR_VALVES = 16  # 16 + k // 16, bit k % 16: valve k as the controller drives it
IR_ACTUATORS = 36  # 36 + 2k, 37 + 2k: actual stroke and velocity of actuator k
IR_FAULT_TEXT = 1000  # 64 registers: the fault in words, ASCII, two characters a register, high byte first
FAULT_TEXT_REGISTERS = 64
STATUS_FAULT, STATUS_WATCHDOG = 0x1, 0x2
FAULT_NONE, FAULT_TOOL, FAULT_WATCHDOG = 0, 1, 2


def to_registers(values, lsb: float) -> list[int]:
    """SI values → 16-bit registers (rounded to the LSB, saturated at the int16 range)."""
    counts = np.clip(np.rint(np.asarray(values, dtype=float) / lsb), -32768, 32767).astype(np.int16)
    return counts.view(np.uint16).tolist()


def from_registers(registers, lsb: float) -> np.ndarray:
    """16-bit registers → SI values."""
    return np.asarray(registers, dtype=np.uint16).view(np.int16).astype(float) * lsb


def pack_bits(bits) -> list[int]:
    """Bools → registers, 16 a register, bit k % 16 of register k // 16."""
    bits = np.asarray(bits, dtype=bool)
    out = [0] * ((len(bits) + 15) // 16)
    for k in np.flatnonzero(bits):
        out[k // 16] |= 1 << (int(k) % 16)
    return out


def unpack_bits(registers, n: int) -> np.ndarray:
    return np.array([bool(registers[k // 16] >> (k % 16) & 1) for k in range(n)], dtype=bool)


def text_to_registers(text: str) -> list[int]:
    data = text.encode("ascii", "replace")[: 2 * FAULT_TEXT_REGISTERS].ljust(2 * FAULT_TEXT_REGISTERS, b"\0")
    return [data[i] << 8 | data[i + 1] for i in range(0, len(data), 2)]


def registers_to_text(registers) -> str:
    return b"".join(bytes((r >> 8, r & 0xFF)) for r in registers).split(b"\0", 1)[0].decode("ascii", "replace")


def check_size(model: GridModel) -> None:
    if model.size > MAX_CUPS:
        raise ValueError(f"the Modbus register map holds at most {MAX_CUPS} cups, this grid has {model.size}")


def chunks(start: int, count: int, most: int) -> list[tuple[int, int]]:
    """(address, count) pieces of at most ``most`` registers covering ``start .. start + count``."""
    return [(a, min(most, start + count - a)) for a in range(start, start + count, most)]


MAX_WRITE, MAX_READ = 123, 125  # registers per FC 16 / FC 4 request (the Modbus PDU limit)
# the actual strokes are read after a frame at most this often, unless the node waits on a mark:
# the node publishes them at GRID_STATE_RATE_HZ, so reading them after every frame (two of a
# 12 × 10 grid's six requests) bought nothing but a slower link
ACTUATOR_READ_PERIOD_S = 1.0 / GRID_STATE_RATE_HZ


class ModbusGridOptions(BackendOptions):
    """``--option`` keys of ``grid/modbus`` (all SI)."""

    host: str = Field("127.0.0.1", description="the grid controller's address")
    port: int = Field(502, ge=1, le=65535, description="its Modbus TCP port")
    unit_id: int = Field(1, ge=0, le=255, description="its Modbus unit (device) id")
    rate_hz: float = Field(
        GRID_CONTROL_RATE_HZ,
        ge=50,
        le=1000,
        description="the grid node's control rate [Hz] (the sim grid's); one frame a control period "
        "unless frame_hz says fewer (a 12 × 10 grid's frame takes four requests: three writes, one read)",
    )
    frame_hz: float | None = Field(
        None,
        ge=10,
        le=1000,
        description="setpoint frames sent per second, a whole number of control periods apart (default: "
        "one a period); the controller interpolates the periods between frames from both frames' stroke, "
        "velocity and acceleration, so a large grid on a slow link keeps its accuracy with fewer frames",
    )
    watchdog_s: float = Field(0.2, ge=0.01, le=10.0, description="the controller brakes after this long without a frame [s]")
    timeout_s: float = Field(0.1, gt=0, le=10.0, description="a request unanswered this long is a link fault [s]")


class ModbusGrid:
    """A grid-node backend (``read``, ``servo``, ``set_suction``, ``suction``, ``fault``,
    ``clear_fault``) that is a Modbus TCP client of the tool's controller.

    One ``servo`` call is one frame: the setpoints (in pieces of at most 123 registers, the one
    holding ``HR_FRAME`` last, since writing it commits the frame), then a read of the status,
    frame echo and valves, and — once a state period, or while the node waits on a mark — of the
    actual strokes (pieces of at most 125). The requests run on an I/O thread of their own: ``servo`` and
    ``set_suction`` only hand over what to send, and ``read`` gives the state read with the last
    frame, because the node calls them holding the lock its heartbeat callback needs (measured:
    with the requests in ``servo``, a 12 × 10 grid's seven requests a frame on a loaded machine
    kept the heartbeat callback from the lock for 30 s). A frame not yet sent when the next
    comes is replaced by it. A failed or refused request — or any error of the socket under it —
    latches a link fault, which only ``clear_fault`` (the node's reset) clears, by reconnecting.

    Since the requests run behind the node's back, two things the node relies on are made
    explicit: ``fault`` changes only in ``servo`` (the start of a control cycle, where the sim
    grid's faults arise too), so one cycle's decisions and its state message agree; and
    ``mark()`` / ``reached(mark)`` tell the node when everything it handed over up to a point
    (the last frame and valves of a trajectory) has been applied by the controller and read back,
    so a trajectory ends only once the state shows where it really ended.
    """

    def __init__(self, model: GridModel, settings: ModbusGridOptions, cycle_s: float) -> None:
        from pymodbus.client import ModbusTcpClient

        check_size(model)
        self.model, self.settings, self.cycle_s = model, settings, cycle_s
        self.where = f"grid controller {settings.host}:{settings.port} unit {settings.unit_id}"
        self._client = ModbusTcpClient(settings.host, port=settings.port, timeout=settings.timeout_s, retries=0)
        n = model.size
        self.s, self.ds = np.zeros(n), np.zeros(n)
        self.suction = np.zeros(n, dtype=bool)
        self._valves = np.zeros(n, dtype=bool)  # as commanded
        self._frame = 0
        self._link = ""  # a communication fault, latched until clear_fault (set by the I/O thread)
        self._controller_fault = ""  # the controller's latched fault as last read (I/O thread)
        self._fault = ""  # what ``fault`` says: the two above as of the last ``servo``
        self._handed = 0  # frames and valve changes handed to the I/O thread so far (control thread)
        self._confirmed = 0  # the last of them written and read back after (I/O thread)
        self._wanted = 0  # the highest mark the node waits on
        self._unsent: list[int] | None = None  # the last period's frame, if not handed over
        self._periods = 0  # servo calls (control periods) so far
        # frames go every this many control periods; the controller interpolates between them
        self.frame_every = 1 if settings.frame_hz is None else max(1, round(1.0 / (cycle_s * settings.frame_hz)))
        self._actuators_read_at = -float("inf")  # monotonic
        self._frame_echo, self._fault_code = 0, FAULT_NONE
        self._io_lock = threading.Lock()  # one request at a time on the client
        self._todo = threading.Condition()  # guards _pending, _valves_dirty, _busy, _closed
        self._pending: tuple[int, list[int]] | None = None  # (its ``_handed``, FRAME and setpoints)
        self._valves_dirty = False
        self._busy = False
        self._closed = False
        self._open()
        self._fault = self.fault_now
        self._io = threading.Thread(target=self._io_loop, name="modbus-grid-io", daemon=True)
        self._io.start()

    # --- Modbus requests (each raises _LinkError) -------------------------------------------
    def _call(self, what: str, request, *args, **kwargs):
        from pymodbus.exceptions import ModbusException

        try:
            reply = request(*args, device_id=self.settings.unit_id, **kwargs)
        except (ModbusException, OSError) as exc:  # a reset connection surfaces as a bare OSError
            raise _LinkError(f"{self.where}: {what} failed ({exc})") from exc
        if reply.isError():
            raise _LinkError(f"{self.where}: {what} refused ({reply})")
        return reply

    def _read_inputs(self, address: int, count: int) -> list[int]:
        out: list[int] = []
        for a, c in chunks(address, count, MAX_READ):
            out += self._call(f"reading input registers {a}..{a + c - 1}", self._client.read_input_registers, a, count=c).registers
        return out

    def _write(self, address: int, values: list[int]) -> None:
        self._call(f"writing holding registers {address}..{address + len(values) - 1}", self._client.write_registers, address, values)

    def _open(self) -> None:
        """Connect, check that the controller is this grid, configure its watchdog, read the state."""
        if not self._client.connect():
            raise _LinkError(f"{self.where}: cannot connect")
        head = self._read_inputs(0, IR_STROKE_LENGTH + 1)
        if head[IR_MAP_VERSION] != MAP_VERSION:
            raise _LinkError(
                f"{self.where} speaks register map version {head[IR_MAP_VERSION]}, this driver version {MAP_VERSION} (docs/grid_modbus.md)"
            )
        rows, cols = head[IR_ROWS], head[IR_COLS]
        if (rows, cols) != (self.model.rows, self.model.cols):
            raise _LinkError(
                f"{self.where} drives {rows} × {cols} cups, the driver was started for "
                f"{self.model.rows} × {self.model.cols} (--rows, --cols)"
            )
        stroke = float(from_registers([head[IR_STROKE_LENGTH]], STROKE_LSB_M)[0])
        if abs(stroke - self.model.stroke_m) > STROKE_LSB_M:
            raise _LinkError(
                f"{self.where} reports a {stroke * 1000:.2f} mm stroke, the grid model has {self.model.stroke_m * 1000:.2f} mm"
            )
        self._write(HR_WATCHDOG_MS, [max(1, round(self.settings.watchdog_s * 1000)), min(65535, round(self.cycle_s * 1e6))])
        self._read_state()
        if self._controller_fault and self._fault_code == FAULT_WATCHDOG:
            # a trip left by the previous session (its end was the cause, and it is gone): a new
            # session clears it; any other latched fault waits for the runtime's reset
            self._write(HR_COMMAND, [COMMAND_RESET])
            self._read_state()
        self._valves = self.suction.copy()

    def _read_state(self) -> None:
        self._read_head()
        self._read_actuators()

    def _read_actuators(self) -> None:
        """The actual strokes and velocities (2N registers: two requests for a 12 × 10 grid)."""
        actual = self._read_inputs(IR_ACTUATORS, 2 * self.model.size)
        self.s, self.ds = from_registers(actual[0::2], STROKE_LSB_M), from_registers(actual[1::2], VELOCITY_LSB_M_S)
        self._actuators_read_at = time.monotonic()

    def _read_head(self) -> None:
        """Status, frame echo, fault code and valves: the registers below the actuators, one request."""
        regs = self._read_inputs(0, IR_ACTUATORS)
        self._frame_echo = regs[IR_FRAME_ECHO]
        self._fault_code = regs[IR_FAULT_CODE]
        self.suction = unpack_bits(regs[IR_VALVES:IR_ACTUATORS], self.model.size)
        if regs[IR_STATUS] & STATUS_FAULT:
            if not self._controller_fault:
                text = registers_to_text(self._read_inputs(IR_FAULT_TEXT, FAULT_TEXT_REGISTERS))
                self._controller_fault = text or f"fault code {self._fault_code}"
        else:
            self._controller_fault = ""

    # --- the backend interface -----------------------------------------------------------------
    @property
    def fault(self) -> str:
        """The link's or the controller's latched fault as of the last ``servo`` ('' = none)."""
        return self._fault

    @property
    def fault_now(self) -> str:
        return self._link or self._controller_fault

    def mark(self) -> int:
        """A token for everything handed over so far (frames and valves), for ``reached``; the
        I/O thread reads the actuators after every frame until it is reached. A reference not
        yet handed over (frames are sent every ``frame_every`` periods) is handed over now."""
        if self._unsent is not None and not self._link:
            self._hand_over()
        with self._todo:
            self._wanted = max(self._wanted, self._handed)
            self._todo.notify()
            return self._handed

    @property
    def confirm_timeout_s(self) -> float:
        """How long the node may wait for ``reached`` [s]: two rounds of requests (the one under
        way when the mark was taken, then the one that reads back after it), each request answered
        just inside ``timeout_s`` — past that the link would have faulted, so a confirmation still
        missing means a controller that answers nothing useful. At least ``GRID_CONFIRM_TIMEOUT_S``."""
        n = self.model.size
        requests = (
            1  # the valves
            + len(chunks(HR_FRAME, 1 + 3 * n, MAX_WRITE))
            + len(chunks(0, IR_ACTUATORS, MAX_READ))
            + len(chunks(IR_ACTUATORS, 2 * n, MAX_READ))
            + 1  # a fault's text
        )
        return max(GRID_CONFIRM_TIMEOUT_S, 2 * requests * self.settings.timeout_s)

    def reached(self, mark: int) -> bool:
        """Whether everything handed over up to ``mark`` was written and the state read after it."""
        return self._confirmed >= mark

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The strokes and velocities read with the last frame (no request)."""
        s, ds = self.s, self.ds  # replaced whole by the I/O thread, never changed in place
        return s.copy(), ds.copy()

    def servo(self, s_ref: np.ndarray, ds_ref: np.ndarray, dds_ref: np.ndarray) -> None:
        """One control period's reference: hand it to the I/O thread as a frame (replacing one not
        yet sent) every ``frame_every`` periods; take up any fault the I/O thread met since the
        last call."""
        self._fault = self.fault_now
        if self._link:
            return
        n = self.model.size
        setpoints = np.empty(3 * n, dtype=np.uint16)
        setpoints[0::3] = to_registers(s_ref, STROKE_LSB_M)
        setpoints[1::3] = to_registers(ds_ref, VELOCITY_LSB_M_S)
        setpoints[2::3] = to_registers(dds_ref, ACCELERATION_LSB_M_S2)
        self._frame = self._frame % 65535 + 1  # counts control periods, sent or not
        self._unsent = [self._frame, *setpoints.tolist()]
        self._periods += 1
        if self._periods % self.frame_every == 0:
            self._hand_over()

    def _hand_over(self) -> None:
        with self._todo:
            self._handed += 1
            self._pending = (self._handed, self._unsent)
            self._unsent = None
            self._todo.notify()

    def set_suction(self, cups: list[int], on: bool) -> None:
        with self._todo:
            self._valves[np.asarray(cups, dtype=int)] = on
            self._valves_dirty = True
            self._handed += 1
            self._todo.notify()

    def _io_loop(self) -> None:
        while True:
            with self._todo:
                self._todo.wait_for(
                    lambda: self._pending is not None or self._valves_dirty or self._confirmed < self._wanted or self._closed
                )
                if self._closed:
                    return
                pending, self._pending = self._pending, None
                valves = [bool(v) for v in self._valves] if self._valves_dirty else None
                handed, wanted = self._handed, self._wanted  # all handed over so far is in this round (or replaced)
                self._valves_dirty, self._busy = False, True
            try:
                with self._io_lock:
                    if self._link:
                        continue
                    if valves is not None:
                        self._call("writing the valve coils", self._client.write_coils, 0, valves)
                    if pending is not None:
                        read = self._send_frame(pending[1])  # its state read comes after the valves' write too
                    elif self._confirmed < wanted:  # the node waits on a mark and nothing is left to send
                        self._read_state()
                        read = True
                    else:
                        read = False
                    if read:
                        self._confirmed = handed
            except _LinkError as exc:
                self._lose_link(str(exc))
            except Exception as exc:  # noqa: BLE001 - the thread must not die silently: the node would run on blind
                self._lose_link(f"{self.where}: {type(exc).__name__}: {exc}")
            finally:
                with self._todo:
                    self._busy = False
                    self._todo.notify_all()

    def _send_frame(self, values: list[int]) -> bool:
        """``values``: FRAME and the setpoints. A frame replaced before it was sent shows as FRAME
        advancing by more than one: the controller then knows how many periods passed. After it
        the head (status, frame echo, valves) is read; the actuators only when their last read is
        a state period old or the node waits on a mark. True when the actuators were read too."""
        for address, count in reversed(chunks(HR_FRAME, len(values), MAX_WRITE)):
            self._write(address, values[address : address + count])  # the piece with HR_FRAME last
        self._read_head()
        if self._frame_echo != values[0]:
            raise _LinkError(f"{self.where} applied frame {self._frame_echo}, not frame {values[0]} just sent")
        if self._confirmed < self._wanted or time.monotonic() - self._actuators_read_at >= ACTUATOR_READ_PERIOD_S:
            self._read_actuators()
            return True
        return False

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait until everything handed over has been sent, the head read after it and any mark
        reached (or the link lost), then take up its fault as ``servo`` would (for tests and tools
        that drive this class directly). A reference not yet due as a frame stays unsent."""

        def idle() -> bool:
            return (
                self._pending is None
                and not self._valves_dirty
                and not self._busy
                and (self._confirmed >= self._wanted or bool(self._link))
            )

        with self._todo:
            done = self._todo.wait_for(idle, timeout=timeout_s)
        self._fault = self.fault_now
        return done

    def clear_fault(self) -> bool:
        """The node's reset: reconnect after a link fault, or ask the controller to clear its latch."""
        with self._io_lock:
            try:
                if self._link:
                    self._client.close()
                    self._link = ""
                    self._controller_fault = ""
                    self._open()
                if self._controller_fault:
                    self._write(HR_COMMAND, [COMMAND_RESET])
                    self._controller_fault = ""
                    self._read_state()
            except _LinkError as exc:
                self._lose_link(str(exc))
            self._fault = self.fault_now
        return not self._fault

    def _lose_link(self, reason: str) -> None:
        self._link = reason
        self.ds = np.zeros_like(self.ds)  # unknown; the controller's watchdog brakes the tool
        self._client.close()

    def close(self) -> None:
        with self._todo:
            self._closed = True
            self._todo.notify_all()
        self._io.join(timeout=5.0)
        self._client.close()


class _LinkError(DrapecellError):
    """A Modbus request that failed, timed out or was refused."""


def serve_modbus(bus, options: DriverOptions, settings: ModbusGridOptions, stop: threading.Event) -> None:
    """Run a grid driver on a Modbus TCP grid controller until ``stop`` is set."""
    from .node import GridNode

    kwargs = {k: v for k, v in (("rows", options.rows), ("cols", options.cols)) if v is not None}
    try:
        model = GridModel(**kwargs)
        check_size(model)
    except ValueError as exc:
        raise DrapecellError(f"grid driver {options.name!r}: {exc}") from exc
    grid = ModbusGrid(model, settings, 1.0 / settings.rate_hz)
    timeout = options.safety_timeout_s if options.safety_timeout_s is not None else SAFETY_TIMEOUT_S
    node = GridNode(bus, options.cell, options.name, grid, model, safety_timeout_s=timeout, rate_hz=settings.rate_hz)
    node.start()
    try:
        stop.wait()
    finally:
        node.shutdown()
        grid.close()


def serve(bus, options: DriverOptions, stop: threading.Event) -> None:
    settings = options.backend_options if options.backend_options is not None else ModbusGridOptions()
    serve_modbus(bus, options, settings, stop)


@hookimpl
def drapecell_register_driver_backends() -> list[DriverBackend]:
    return [
        DriverBackend(
            "grid", "modbus", serve, "a grid tool's controller over Modbus TCP (register map: docs/grid_modbus.md)", ModbusGridOptions
        )
    ]
