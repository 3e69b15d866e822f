"""A stand-in UR controller for testing the ``cobot/ur_rtde`` backend where no robot is reachable.

It is a server, not a mock of the Python API: the unmodified ur-rtde library connects to it over
TCP exactly as to a robot, on the robot's fixed ports of one loopback address (127.x.y.z):

* **RTDE** (port 30004), protocol version 2 as UR's RTDE guide specifies it: a 3-byte header
  (uint16 size, uint8 type, big-endian), ``V`` request protocol version, ``v`` get controller
  version, ``O`` setup outputs (frequency + variable names → recipe id + types, ``NOT_FOUND`` for
  a variable this controller does not model), ``I`` setup inputs (``IN_USE`` when another
  connection owns the variable), ``S`` start, ``P`` pause, ``U`` data packages both ways. Every
  connection gets its outputs at its own frequency, from the controller's cycle.
* **The script interface** (port 30003, also 30002): receives the URScript program ur-rtde
  uploads (``def rtde_control(): … end``). URScript is not interpreted; instead the controller
  runs, each cycle, what that program's main loop does with the RTDE registers: read the command
  from ``input_int_register_0``, run it, and answer in ``output_int_register_0`` (1 ready, 2 done).
  Only the commands the backend uses are emulated (servoJ 11, speedStop 15, servoStop 16, stopJ
  34, watchdog 99, stop script 255); any other stops the program with a message, as a script
  error would on a robot, so an unexpected command fails loudly.
* **The dashboard server** (port 29999): line commands (``PolyscopeVersion``, ``get serial
  number``, ``is in remote control``, ``safetystatus``, ``unlock protective stop`` — refused in the
  first ``unlock_delay_s`` after the stop, as PolyScope refuses it for 5 s —, ``close safety popup``,
  ``power on``, ``brake release``, ``stop`` …).

The arm behind it is a kinematic stand-in, not a model of UR's servo: ``servoj``'s target is
followed through a first-order lag with the lookahead time as its time constant (the lag
ur-rtde's users see from servoJ's lookahead), clipped to the joint speed and acceleration limits.
A protective stop brakes the arm to rest (stop category 2), pauses the program, sets safety mode 3
and the protective-stop bit; an emergency stop also powers the arm off. The test drives those
through ``protective_stop()``, ``emergency_stop()`` and friends, and reads what arrived in
``events`` (each with its ``time.monotonic()`` stamp, comparable across processes on Linux).
"""

from __future__ import annotations

import errno
import random
import socket
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

RTDE_PORT, DASHBOARD_PORT, SCRIPT_PORTS = 30004, 29999, (30003, 30002)
HEADER = struct.Struct(">HB")

# RTDE message types (ASCII letters)
REQUEST_PROTOCOL_VERSION, GET_URCONTROL_VERSION, TEXT_MESSAGE = ord("V"), ord("v"), ord("M")
DATA_PACKAGE, SETUP_OUTPUTS, SETUP_INPUTS, START, PAUSE = ord("U"), ord("O"), ord("I"), ord("S"), ord("P")

FORMATS = {
    "DOUBLE": "d",
    "UINT32": "I",
    "INT32": "i",
    "UINT64": "Q",
    "VECTOR6D": "6d",
    "VECTOR3D": "3d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
    "BOOL": "?",
    "UINT8": "B",
}

# robot modes, safety modes, runtime states as the RTDE guide numbers them
ROBOT_POWER_OFF, ROBOT_IDLE, ROBOT_RUNNING = 3, 5, 7
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7
RUNTIME_STOPPED, RUNTIME_PLAYING, RUNTIME_PAUSED = 1, 2, 4
# safety_status_bits
BIT_NORMAL, BIT_PROTECTIVE, BIT_ROBOT_ESTOP, BIT_ESTOP, BIT_STOPPED_BY_SAFETY = 0, 2, 6, 7, 10

CMD_NONE, CMD_SERVOJ, CMD_SPEED_STOP, CMD_SERVO_STOP, CMD_STOPJ, CMD_WATCHDOG, CMD_STOP_SCRIPT = 0, 11, 15, 16, 34, 99, 255
REALTIME_CMDS = {24, 11, 9, 10, 6, 25, 26, 27, 38, 58}  # the program's main loop answers these at once

E_SERIES = {"version": (5, 11, 1, 108318), "polyscope": "URSoftware 5.11.1.108318 (Dec 09 2021)", "rate_hz": 500.0}
CB3 = {"version": (3, 15, 7, 106331), "polyscope": "URSoftware 3.15.7.106331 (Mar 09 2022)", "rate_hz": 125.0}

JOINT_SPEED_MAX_RAD_S = np.array([2.0944, 2.0944, 3.1416, 3.1416, 3.1416, 3.1416])  # UR10e joint speed limits
JOINT_ACCEL_MAX_RAD_S2 = 40.0
BRAKE_DECEL_RAD_S2 = 15.0  # a protective stop's deceleration (category 2: along the path, controlled)
FOLLOWING_ERROR_RAD = 0.5  # a servo target this far from the arm is refused with a protective stop


def _variable_types() -> dict[str, str]:
    types = {
        "timestamp": "DOUBLE",
        "target_q": "VECTOR6D",
        "target_qd": "VECTOR6D",
        "target_qdd": "VECTOR6D",
        "actual_q": "VECTOR6D",
        "actual_qd": "VECTOR6D",
        "robot_mode": "INT32",
        "joint_mode": "VECTOR6INT32",
        "safety_mode": "INT32",
        "safety_status_bits": "UINT32",
        "runtime_state": "UINT32",
        "robot_status_bits": "UINT32",
        "speed_scaling": "DOUBLE",
        "target_speed_fraction": "DOUBLE",
        "actual_execution_time": "DOUBLE",
    }
    for i in range(48):
        types[f"output_int_register_{i}"] = "INT32"
        types[f"output_double_register_{i}"] = "DOUBLE"
        types[f"input_int_register_{i}"] = "INT32"
        types[f"input_double_register_{i}"] = "DOUBLE"
    types["external_force_torque"] = "VECTOR6D"
    return types


VARIABLE_TYPES = _variable_types()


@dataclass
class Event:
    t: float  # time.monotonic()
    kind: str
    data: dict = field(default_factory=dict)


@dataclass
class _Recipe:
    id: int
    names: list[str]
    types: list[str]

    @property
    def fmt(self) -> struct.Struct:
        return struct.Struct(">" + "".join(FORMATS[t] for t in self.types))


class _RtdeConnection:
    """One client on port 30004: its protocol state, recipes and output frequency."""

    def __init__(self, controller: "URController", sock: socket.socket) -> None:
        self.c, self.sock = controller, sock
        self.outputs: list[tuple[_Recipe, float]] = []
        self.inputs: dict[int, _Recipe] = {}
        self.started = False
        self.protocol = 0
        self._send_lock = threading.Lock()
        self._alive = True

    def send(self, kind: int, payload: bytes) -> None:
        with self._send_lock:
            if not self._alive:
                return
            try:
                self.sock.sendall(HEADER.pack(HEADER.size + len(payload), kind) + payload)
            except OSError:
                self._alive = False

    def serve(self) -> None:
        buf = b""
        try:
            while True:
                while len(buf) < HEADER.size or len(buf) < HEADER.unpack_from(buf)[0]:
                    chunk = self.sock.recv(65536)
                    if not chunk:
                        return
                    buf += chunk
                size, kind = HEADER.unpack_from(buf)
                self.handle(kind, buf[HEADER.size : size])
                buf = buf[size:]
        except OSError:
            return
        finally:
            self._alive = False
            self.c._drop_rtde(self)

    def handle(self, kind: int, payload: bytes) -> None:
        c = self.c
        if kind == REQUEST_PROTOCOL_VERSION:
            (self.protocol,) = struct.unpack(">H", payload[:2])
            self.send(kind, struct.pack(">B", 1 if self.protocol in (1, 2) else 0))
        elif kind == GET_URCONTROL_VERSION:
            self.send(kind, struct.pack(">IIII", *c.flavour["version"]))
        elif kind == SETUP_OUTPUTS:
            (frequency,) = struct.unpack(">d", payload[:8])
            names = [n for n in payload[8:].decode().split(",") if n]
            types = [VARIABLE_TYPES.get(n, "NOT_FOUND") if not n.startswith("input_") else "NOT_FOUND" for n in names]
            recipe = _Recipe(len(self.outputs) + 1, names, types)
            if "NOT_FOUND" not in types:
                self.outputs.append((recipe, min(frequency, c.rate_hz)))
            self.send(kind, struct.pack(">B", recipe.id if "NOT_FOUND" not in types else 0) + ",".join(types).encode())
        elif kind == SETUP_INPUTS:
            names = [n for n in payload.decode().split(",") if n]
            types = []
            for n in names:
                owner = c.input_owner.get(n)
                if not n.startswith("input_") and n != "external_force_torque":
                    types.append("NOT_FOUND")
                elif owner is not None and owner is not self:
                    types.append("IN_USE")
                else:
                    types.append(VARIABLE_TYPES.get(n, "NOT_FOUND"))
            ok = all(t in FORMATS for t in types)
            recipe = _Recipe(len(self.inputs) + 1, names, types)
            if ok:
                self.inputs[recipe.id] = recipe
                for n in names:
                    c.input_owner[n] = self
            self.send(kind, struct.pack(">B", recipe.id if ok else 0) + ",".join(types).encode())
        elif kind == START:
            self.started = bool(self.outputs) or bool(self.inputs)
            self.send(kind, struct.pack(">B", 1 if self.started else 0))
        elif kind == PAUSE:
            self.started = False
            self.send(kind, struct.pack(">B", 1))
        elif kind == DATA_PACKAGE:
            recipe = self.inputs.get(payload[0])
            if recipe is None or not self.started:
                c.event("rtde_input_refused", recipe=payload[0])
                return
            values = recipe.fmt.unpack(payload[1 : 1 + recipe.fmt.size])
            c._write_inputs(recipe.names, values)


class URController:
    """The stand-in controller; ``flavour`` is ``E_SERIES`` (500 Hz) or ``CB3`` (125 Hz)."""

    def __init__(
        self, flavour: dict = E_SERIES, q0: np.ndarray | None = None, *, unlock_delay_s: float = 5.0, host: str | None = None, seed: int = 0
    ) -> None:
        self.flavour = flavour
        self.rate_hz = float(flavour["rate_hz"])
        self.dt = 1.0 / self.rate_hz
        self.unlock_delay_s = unlock_delay_s
        self.q = np.array(q0 if q0 is not None else np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0]), dtype=float)
        self.dq = np.zeros(6)
        self.servo_filtered = self.q.copy()
        self.servo_target: np.ndarray | None = None
        self.servo_lookahead_s = 0.1
        self.robot_mode, self.safety_mode, self.runtime_state = ROBOT_RUNNING, SAFETY_NORMAL, RUNTIME_STOPPED
        self.protective_since: float | None = None
        self.in_int = [0] * 48
        self.in_double = [0.0] * 48
        self.out_int = [0] * 48
        self.out_double = [0.0] * 48
        self.input_owner: dict[str, _RtdeConnection] = {}
        self.events: list[Event] = []
        self.samples: deque = deque(maxlen=500_000)
        self.scripts: list[str] = []
        self.executing_cmd = False
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._conns: list[_RtdeConnection] = []
        self._sockets: list[socket.socket] = []
        self._threads: list[threading.Thread] = []
        self._running = False
        self._tick = 0
        self._t0 = time.monotonic()
        self.host = host or self._free_loopback(seed)

    # --- sockets -------------------------------------------------------------------------
    @staticmethod
    def _free_loopback(seed: int) -> str:
        """A 127.x.y.z address where every port this controller needs is free (the robot's ports
        are fixed, so tests in parallel use different addresses, not different ports)."""
        rng = random.Random(seed ^ (time.monotonic_ns() & 0xFFFF))
        for _ in range(200):
            host = f"127.{rng.randrange(1, 255)}.{rng.randrange(0, 255)}.{rng.randrange(2, 255)}"
            probes = []
            try:
                for port in (RTDE_PORT, DASHBOARD_PORT, *SCRIPT_PORTS):
                    s = socket.socket()
                    probes.append(s)
                    s.bind((host, port))
                return host
            except OSError as exc:
                if exc.errno not in (errno.EADDRINUSE, errno.EADDRNOTAVAIL):
                    raise
            finally:
                for s in probes:
                    s.close()
        raise RuntimeError("no free loopback address for the test controller")

    def start(self) -> "URController":
        self._running = True
        for port, handler in (
            (RTDE_PORT, self._serve_rtde),
            (DASHBOARD_PORT, self._serve_dashboard),
            *((p, self._serve_script) for p in SCRIPT_PORTS),
        ):
            s = socket.socket()
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((self.host, port))
            s.listen(8)
            self._sockets.append(s)
            self._spawn(self._accept_loop, s, handler)
        self._spawn(self._control_loop)
        return self

    def close(self) -> None:
        self._running = False
        for s in self._sockets:
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()
        with self._lock:
            conns = list(self._conns)
        for conn in conns:
            try:
                conn.sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        for t in self._threads:
            t.join(timeout=2.0)

    def __enter__(self) -> "URController":
        return self.start()

    def __exit__(self, *_exc) -> None:
        self.close()

    def _spawn(self, target, *args) -> None:
        t = threading.Thread(target=target, args=args, daemon=True)
        t.start()
        self._threads.append(t)

    def _accept_loop(self, server: socket.socket, handler) -> None:
        while self._running:
            try:
                sock, _ = server.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._spawn(handler, sock)

    def _serve_rtde(self, sock: socket.socket) -> None:
        conn = _RtdeConnection(self, sock)
        with self._lock:
            self._conns.append(conn)
        conn.serve()
        sock.close()

    def _drop_rtde(self, conn: _RtdeConnection) -> None:
        with self._lock:
            if conn in self._conns:
                self._conns.remove(conn)
            for name in [n for n, owner in self.input_owner.items() if owner is conn]:
                del self.input_owner[name]

    def _write_inputs(self, names: list[str], values: tuple) -> None:
        now = time.monotonic()
        with self._lock:
            flat = list(values)
            for name in names:
                fmt = FORMATS[VARIABLE_TYPES[name]]
                n = int(fmt[:-1]) if len(fmt) > 1 else 1
                value, flat = (flat[0] if n == 1 else flat[:n]), flat[n:]
                if name.startswith("input_int_register_"):
                    self.in_int[int(name.rsplit("_", 1)[1])] = value
                elif name.startswith("input_double_register_"):
                    self.in_double[int(name.rsplit("_", 1)[1])] = value
            cmd = self.in_int[0]
            if cmd == CMD_SERVOJ and names[0] == "input_int_register_0":
                self.events.append(
                    Event(
                        now,
                        "servoj",
                        {"q": list(self.in_double[:6]), "t": self.in_double[8], "lookahead": self.in_double[9], "gain": self.in_double[10]},
                    )
                )
            elif cmd not in (CMD_NONE, CMD_WATCHDOG):
                self.events.append(Event(now, "command", {"cmd": cmd}))

    def _serve_script(self, sock: socket.socket) -> None:
        text = ""
        try:
            while self._running:
                chunk = sock.recv(65536)
                if not chunk:
                    return
                text += chunk.decode(errors="replace")
                while True:
                    program, text = self._split_program(text)
                    if program is None:
                        break
                    self._load_program(program)
        except OSError:
            return
        finally:
            sock.close()

    @staticmethod
    def _split_program(text: str) -> tuple[str | None, str]:
        """A complete ``def name(): … end`` program at the start of ``text`` (or None)."""
        start = text.find("def ")
        if start < 0:
            return None, text
        end = text.find("\nend\n", start)
        if end < 0:
            return None, text
        return text[start : end + 5], text[end + 5 :]

    def _load_program(self, program: str) -> None:
        with self._lock:
            self.scripts.append(program)
            name = program[4 : program.find("(")]
            if self.robot_mode != ROBOT_RUNNING or self.safety_mode != SAFETY_NORMAL:
                self.event("program_refused", name=name, reason="robot not running or not in normal safety mode")
                return
            # a new program replaces the one running (as the secondary interface does)
            self.runtime_state = RUNTIME_PLAYING
            self.executing_cmd = False
            self.servo_target = None
            self.out_int[0] = 1  # the program's first act: signal_ready()
            self.event("program_started", name=name, registers_offset_ok="reg_offset_int = 0" in program)

    def _serve_dashboard(self, sock: socket.socket) -> None:
        f = sock.makefile("rwb", buffering=0)
        try:
            f.write(b"Connected: Universal Robots Dashboard Server\n")
            for raw in f:
                line = raw.decode(errors="replace").strip()
                reply = self._dashboard(line)
                f.write((reply + "\n").encode())
                if line == "quit":
                    return
        except OSError:
            return
        finally:
            sock.close()

    def _dashboard(self, line: str) -> str:
        with self._lock:
            self.event("dashboard", command=line)
            safety_names = {
                SAFETY_NORMAL: "NORMAL",
                SAFETY_PROTECTIVE_STOP: "PROTECTIVE_STOP",
                SAFETY_ROBOT_EMERGENCY_STOP: "ROBOT_EMERGENCY_STOP",
            }
            robot_names = {ROBOT_POWER_OFF: "POWER_OFF", ROBOT_IDLE: "IDLE", ROBOT_RUNNING: "RUNNING"}
            if line == "PolyscopeVersion":
                return self.flavour["polyscope"]
            if line == "get serial number":
                return "20205500001"
            if line == "is in remote control":
                return "true"
            if line == "get robot model":
                return "UR10"
            if line == "safetystatus":
                return f"Safetystatus: {safety_names[self.safety_mode]}"
            if line == "safetymode":
                return f"Safetymode: {safety_names[self.safety_mode]}"
            if line == "robotmode":
                return f"Robotmode: {robot_names[self.robot_mode]}"
            if line == "programState":
                return "PLAYING rtde_control" if self.runtime_state == RUNTIME_PLAYING else "STOPPED rtde_control"
            if line == "unlock protective stop":
                if self.safety_mode != SAFETY_PROTECTIVE_STOP:
                    return "Cannot unlock protective stop: the robot is not in protective stop"
                if time.monotonic() - self.protective_since < self.unlock_delay_s:
                    return (
                        f"Cannot unlock protective stop until {self.unlock_delay_s:g}s after occurrence. "
                        "Always inspect cause of protective stop before unlocking"
                    )
                self.safety_mode, self.protective_since = SAFETY_NORMAL, None
                self.runtime_state = RUNTIME_STOPPED
                self.event("protective_stop_unlocked")
                return "Protective stop releasing"
            if line == "close safety popup":
                return "closing safety popup"
            if line == "close popup":
                return "closing popup"
            if line == "stop":
                self._stop_program("dashboard stop")
                return "Stopped"
            if line == "power on":
                if self.safety_mode == SAFETY_NORMAL and self.robot_mode == ROBOT_POWER_OFF:
                    self.robot_mode = ROBOT_IDLE
                return "Powering on"
            if line == "brake release":
                if self.robot_mode == ROBOT_IDLE:
                    self.robot_mode = ROBOT_RUNNING
                return "Brake releasing"
            if line == "power off":
                self._stop_program("power off")
                self.robot_mode = ROBOT_POWER_OFF
                return "Powering off"
            if line.startswith("addToLog"):
                return "Added log message"
            return f"could not understand: '{line}'"

    # --- what a test does at the "pendant" --------------------------------------------------
    def protective_stop(self, reason: str = "test: protective stop") -> None:
        with self._lock:
            if self.safety_mode == SAFETY_PROTECTIVE_STOP:
                return
            self.safety_mode = SAFETY_PROTECTIVE_STOP
            self.protective_since = time.monotonic()
            self._pause_program()
            self.event("protective_stop", reason=reason, published=False)

    def emergency_stop(self) -> None:
        with self._lock:
            self.safety_mode = SAFETY_ROBOT_EMERGENCY_STOP
            self._stop_program("emergency stop")
            self.robot_mode = ROBOT_POWER_OFF
            self.event("emergency_stop", published=False)

    def release_emergency_stop(self) -> None:
        with self._lock:
            if self.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP:
                self.safety_mode = SAFETY_NORMAL
                self.event("emergency_stop_released")

    def wait_for(self, predicate, timeout_s: float = 10.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while not predicate(self):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(
                        f"test controller: timed out waiting for {what or predicate}; last events: {[e.kind for e in self.events[-10:]]}"
                    )
                self._changed.wait(min(left, 0.05))

    def first(self, kind: str, after: float = 0.0) -> Event | None:
        with self._lock:
            return next((e for e in self.events if e.kind == kind and e.t >= after), None)

    def event(self, kind: str, **data) -> None:
        with self._changed:
            self.events.append(Event(time.monotonic(), kind, data))
            self._changed.notify_all()

    # --- the program's main loop and the arm ------------------------------------------------
    def _pause_program(self) -> None:
        if self.runtime_state == RUNTIME_PLAYING:
            self.runtime_state = RUNTIME_PAUSED
        self.servo_target = None

    def _stop_program(self, reason: str) -> None:
        if self.runtime_state != RUNTIME_STOPPED:
            self.event("program_stopped", reason=reason)
        self.runtime_state = RUNTIME_STOPPED
        self.servo_target = None
        self.executing_cmd = False

    def _program_cycle(self) -> None:
        """What rtde_control.script's main loop does in one ``sync()``: read the command register,
        run the command, answer in output_int_register_0."""
        if self.runtime_state != RUNTIME_PLAYING:
            return
        cmd = self.in_int[0]
        if cmd in REALTIME_CMDS:
            self._process(cmd)
            self.out_int[0] = 1
        elif cmd in (CMD_NONE, CMD_WATCHDOG):
            self.executing_cmd = False
            self.out_int[0] = 1
        elif not self.executing_cmd:
            self.executing_cmd = True
            if self._process(cmd):
                self.out_int[0] = 2

    def _process(self, cmd: int) -> bool:
        if cmd == CMD_SERVOJ:
            lookahead, gain = self.in_double[9], self.in_double[10]
            if not (0.03 <= lookahead <= 0.2 and 100 <= gain <= 2000):
                self._stop_program(f"servoj: lookahead {lookahead} or gain {gain} out of range")
                return False
            target = np.array(self.in_double[:6])
            if np.max(np.abs(target - self.q)) > FOLLOWING_ERROR_RAD:
                self.protective_stop("servoj target too far from the arm (following error)")
                return False
            if self.servo_target is None:
                self.servo_filtered = self.q.copy()
            self.servo_target, self.servo_lookahead_s = target, lookahead
            return True
        if cmd in (CMD_SERVO_STOP, CMD_SPEED_STOP, CMD_STOPJ):
            self.servo_target = None  # kill servo_thrd, then stopj(deceleration): the arm brakes below
            self.event("servo_stop" if cmd == CMD_SERVO_STOP else "stop", cmd=cmd, dq=float(np.max(np.abs(self.dq))))
            return True
        if cmd == CMD_STOP_SCRIPT:
            self._stop_program("stop script command")
            return False
        self._stop_program(f"the test controller does not emulate command {cmd}")
        return False

    def _arm_cycle(self, dt: float) -> None:
        """One servo cycle over ``dt``, the wall time since the last (a loaded test machine
        delays cycles; the arm must not slow down with them, as a real controller's does not)."""
        if self.servo_target is not None and self.robot_mode == ROBOT_RUNNING and self.safety_mode == SAFETY_NORMAL:
            alpha = dt / (self.servo_lookahead_s + dt)
            self.servo_filtered = self.servo_filtered + alpha * (self.servo_target - self.servo_filtered)
            wanted = (self.servo_filtered - self.q) / dt
            step = JOINT_ACCEL_MAX_RAD_S2 * dt
            dq = np.clip(np.clip(wanted, self.dq - step, self.dq + step), -JOINT_SPEED_MAX_RAD_S, JOINT_SPEED_MAX_RAD_S)
        else:  # no servo running, or a stop: brake to rest
            step = BRAKE_DECEL_RAD_S2 * dt
            dq = np.sign(self.dq) * np.maximum(np.abs(self.dq) - step, 0.0)
        self.q = self.q + 0.5 * (self.dq + dq) * dt
        self.dq = dq

    def _outputs(self) -> dict[str, object]:
        bits = 0
        if self.safety_mode == SAFETY_NORMAL:
            bits |= 1 << BIT_NORMAL
        if self.safety_mode == SAFETY_PROTECTIVE_STOP:
            bits |= (1 << BIT_PROTECTIVE) | (1 << BIT_STOPPED_BY_SAFETY)
        if self.safety_mode == SAFETY_ROBOT_EMERGENCY_STOP:
            bits |= (1 << BIT_ROBOT_ESTOP) | (1 << BIT_ESTOP) | (1 << BIT_STOPPED_BY_SAFETY)
        status = (1 if self.robot_mode != ROBOT_POWER_OFF else 0) | (2 if self.runtime_state == RUNTIME_PLAYING else 0)
        target = self.servo_filtered if self.servo_target is not None else self.q
        values: dict[str, object] = {
            "timestamp": self._tick * self.dt,
            "actual_q": self.q.tolist(),
            "actual_qd": self.dq.tolist(),
            "target_q": list(map(float, target)),
            "target_qd": self.dq.tolist(),
            "target_qdd": [0.0] * 6,
            "robot_mode": self.robot_mode,
            "joint_mode": [253 if self.robot_mode == ROBOT_RUNNING else 236] * 6,
            "safety_mode": self.safety_mode,
            "safety_status_bits": bits,
            "runtime_state": self.runtime_state,
            "robot_status_bits": status,
            "speed_scaling": 1.0,
            "target_speed_fraction": 1.0,
            "actual_execution_time": 0.0,
        }
        for i in range(48):
            values[f"output_int_register_{i}"] = self.out_int[i]
            values[f"output_double_register_{i}"] = self.out_double[i]
        return values

    def _control_loop(self) -> None:
        next_at = last = time.perf_counter()
        while self._running:
            now = time.perf_counter()
            dt, last = min(max(now - last, 1e-4), 5 * self.dt), now
            with self._lock:
                self._program_cycle()
                self._arm_cycle(dt)
                if self.servo_target is not None:  # (time, actual q, the servoJ target), for tracking figures
                    self.samples.append((time.monotonic(), self.q.tolist(), self.servo_target.tolist()))
                values = self._outputs()
                conns = [c for c in self._conns if c.started]
                for e in self.events[-4:]:
                    if e.kind in ("protective_stop", "emergency_stop") and not e.data.get("published"):
                        e.data["published"] = True
                        self.event(f"{e.kind}_sent")  # in the data packages of this cycle, sent below
                self._tick += 1
                tick = self._tick
                self._changed.notify_all()
            for conn in conns:
                for recipe, frequency in conn.outputs:
                    every = max(1, round(self.rate_hz / frequency))
                    if tick % every == 0:
                        flat: list = []
                        for name in recipe.names:
                            v = values[name]
                            flat.extend(v if isinstance(v, list) else [v])
                        conn.send(DATA_PACKAGE, struct.pack(">B", recipe.id) + recipe.fmt.pack(*flat))
            next_at += self.dt
            delay = next_at - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            elif delay < -50 * self.dt:
                next_at = time.perf_counter()

    @property
    def servo_events(self) -> list[Event]:
        with self._lock:
            return [e for e in self.events if e.kind == "servoj"]


def period_stats(times: list[float], period_s: float) -> dict[str, float]:
    """Arrival-interval statistics of a command stream: mean period and |interval − period| p50/p99/max [s]."""
    intervals = np.diff(np.asarray(times))
    if intervals.size == 0:
        return {"n": 0}
    jitter = np.abs(intervals - period_s)
    return {
        "n": int(intervals.size),
        "mean_period_s": float(intervals.mean()),
        "jitter_p50_s": float(np.percentile(jitter, 50)),
        "jitter_p99_s": float(np.percentile(jitter, 99)),
        "jitter_max_s": float(jitter.max()),
    }


FLAVOURS = {"e-series": E_SERIES, "cb3": CB3}


class ControllerProcess:
    """The controller in a process of its own, driven from the test through a pipe.

    ur-rtde's Python constructors hold the GIL while they wait for the controller's answers, so
    the two cannot share an interpreter; and a controller of its own keeps its 500 Hz cycle off
    the test's threads. ``spawn``, not ``fork``: the test process runs zenoh threads."""

    def __init__(self, flavour: str = "e-series", q0: list[float] | None = None, unlock_delay_s: float = 5.0) -> None:
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._lock = threading.Lock()
        self._proc = ctx.Process(target=_child_main, args=(child, flavour, q0, unlock_delay_s), daemon=True)
        self._proc.start()
        self.flavour = FLAVOURS[flavour]
        self.rate_hz = float(self.flavour["rate_hz"])
        self.host = self._call("host", timeout_s=30.0)

    def _call(self, name: str, *args, timeout_s: float = 30.0):
        with self._lock:
            self._conn.send((name, args))
            if not self._conn.poll(timeout_s):
                raise AssertionError(f"test controller did not answer {name!r} within {timeout_s} s")
            ok, value = self._conn.recv()
        if not ok:
            raise AssertionError(value)
        return value

    def protective_stop(self, reason: str = "test: protective stop") -> None:
        self._call("protective_stop", reason)

    def emergency_stop(self) -> None:
        self._call("emergency_stop")

    def release_emergency_stop(self) -> None:
        self._call("release_emergency_stop")

    def events(self, kind: str | None = None) -> list[Event]:
        return [Event(*e) for e in self._call("events", kind)]

    def wait_event(self, kind: str, after: float = 0.0, timeout_s: float = 10.0) -> Event:
        """The first ``kind`` event at or after monotonic time ``after``, waiting for it."""
        return Event(*self._call("wait_event", kind, after, timeout_s, timeout_s=timeout_s + 5.0))

    def samples(self, after: float = 0.0) -> list[tuple[float, list[float], list[float]]]:
        """(monotonic time, actual q, servoJ target) of every controller cycle a servo ran, since ``after``."""
        return self._call("samples", after)

    def snapshot(self) -> dict:
        return self._call("snapshot")

    def close(self) -> None:
        if self._proc.is_alive():
            try:
                self._call("close", timeout_s=10.0)
            except (AssertionError, OSError, EOFError):
                pass
        self._proc.join(timeout=10.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()

    def __enter__(self) -> "ControllerProcess":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()


def _child_main(conn, flavour: str, q0, unlock_delay_s: float) -> None:
    from drapecell.core.realtime import claim_realtime

    claim_realtime()  # a controller's cycle is real-time; on a loaded test machine it must not starve
    controller = URController(FLAVOURS[flavour], None if q0 is None else np.asarray(q0), unlock_delay_s=unlock_delay_s)
    controller.start()
    try:
        while True:
            name, args = conn.recv()
            try:
                if name == "close":
                    conn.send((True, None))
                    return
                if name == "host":
                    value = controller.host
                elif name == "events":
                    with controller._lock:
                        value = [(e.t, e.kind, dict(e.data)) for e in controller.events if args[0] in (None, e.kind)]
                elif name == "wait_event":
                    kind, after, timeout_s = args
                    controller.wait_for(lambda c: c.first(kind, after) is not None, timeout_s, f"event {kind!r}")
                    e = controller.first(kind, after)
                    value = (e.t, e.kind, dict(e.data))
                elif name == "samples":
                    with controller._lock:
                        value = [s for s in controller.samples if s[0] >= args[0]]
                elif name == "snapshot":
                    with controller._lock:
                        value = {
                            "q": controller.q.tolist(),
                            "dq": controller.dq.tolist(),
                            "safety_mode": controller.safety_mode,
                            "robot_mode": controller.robot_mode,
                            "runtime_state": controller.runtime_state,
                            "servoing": controller.servo_target is not None,
                            "scripts": len(controller.scripts),
                        }
                else:
                    value = getattr(controller, name)(*args)
                conn.send((True, value))
            except AssertionError as exc:
                conn.send((False, str(exc)))
    except (EOFError, OSError):
        return
    finally:
        controller.close()


__all__ = ["URController", "ControllerProcess", "E_SERIES", "CB3", "Event", "period_stats"]


def driver_args(host: str, lookahead_s: float, safety_timeout_s: float, connect: str) -> list[str]:
    """The ``drapecell`` arguments of a ur_rtde arm driver named ``arm`` in cell ``sim`` on the
    stand-in controller at ``host`` (the tests and the bench start it the same way)."""
    return [
        "driver", "cobot", "--backend", "ur_rtde", "--name", "arm", "--cell", "sim",
        "--option", f"host={host}", "--option", f"lookahead_time_s={lookahead_s}",
        "--safety-timeout", str(safety_timeout_s), "--connect", connect,
    ]  # fmt: skip
