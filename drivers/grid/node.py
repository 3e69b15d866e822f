"""The grid driver's protocol side: commands, acceptance, the control loop, fail-safe stops.

Backend-independent, like the cobot node: it drives any object with ``read()``, ``servo(s, ṡ, s̈)``,
``set_suction(cups, on)``, ``suction``, ``fault`` and ``clear_fault()``. One control thread owns
the motion; zenoh callbacks only change requests under a lock and answer at once.

Fail-safe rules (PROTOCOL.md): a missing heartbeat (past ``safety_timeout_s``), a safety stop or
a ``stop`` command latch a protective stop — every actuator decelerates along the planned
profiles with one jerk-limited ramp of the path clock (so the cups keep their relative shape
and the interlinks hold) and holds; the trajectory ends ``aborted``; valves keep their state
(a held ply is not dropped). Only ``reset`` clears the latch, and only when the cause is gone.
A trajectory with ``start_at`` is accepted at once and its clock starts at that UNIX time, so
the grid and the arm can start together.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from drapecell.core.bus import Bus
from drapecell.core.errors import MessageError
from drapecell.core.limits import GRID_CONTROL_RATE_HZ, GRID_STATE_RATE_HZ, PROGRESS_RATE_HZ, SAFETY_TIMEOUT_S
from drapecell.core.messages import (
    Ack, GridState, GridTrajectory, Progress, SafetyState, alive_key, decode, device_key, safety_state_key,
)
from drapecell.core.draping.grid_model import GridModel
from drapecell.core.motion.time_scaling import PathClock, clock_limits, sample_at

from ..protocol_parts import HeartbeatWatch, decode_command, run_paced
from . import acceptance


class GridNode:
    def __init__(self, bus: Bus, cell: str, name: str, grid, model: GridModel,
                 *, safety_timeout_s: float = SAFETY_TIMEOUT_S, rate_hz: float = GRID_CONTROL_RATE_HZ) -> None:
        self.bus, self.cell, self.name, self.grid, self.model = bus, cell, name, grid, model
        self.safety_timeout_s = safety_timeout_s
        self.cycle_s = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self._lock = threading.RLock()
        self._latched = ""
        self._pause_requested = False
        self._paused_reported = False
        self._active: acceptance.Accepted | None = None
        self._clock: PathClock | None = None
        self._next_event = 0
        s, _ = grid.read()
        self._hold = s
        self.heartbeat = HeartbeatWatch(safety_timeout_s)
        self._state_seq = 0
        self._progress_seq = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self._handles: list = []

    def _key(self, leaf: str) -> str:
        return device_key(self.cell, "grid", self.name, leaf)

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        decode(SafetyState, SafetyState(seq=0, speed_scale=1.0, stop=False, zone="clear",
                                        separation_required=0.0).model_dump_json().encode())  # warm the codec
        self._state_pub = self.bus.publisher(self._key("state"))
        self._progress_pub = self.bus.publisher(self._key("progress"))
        self._handles = [
            self.bus.subscribe(safety_state_key(self.cell), self._on_safety),
            self.bus.serve(self._key("execute"), self._on_execute),
            self.bus.serve(self._key("stop"), self._on_stop),
            self.bus.serve(self._key("reset"), self._on_reset),
            self.bus.serve(self._key("pause"), self._on_pause),
            self.bus.serve(self._key("resume"), self._on_resume),
        ]
        self._running = True
        self._thread = threading.Thread(target=self._loop, name=f"grid-{self.name}", daemon=True)
        self._thread.start()
        self._handles.append(self.bus.token(alive_key(self.cell, "grid", self.name)))

    def shutdown(self, timeout_s: float = 5.0) -> None:
        """Stop any motion (jerk-limited), then end the loop and withdraw from the bus."""
        with self._lock:
            self._latch("driver shutting down")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if self._active is None:
                    break
            time.sleep(self.cycle_s)
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        for handle in reversed(self._handles):
            handle.close()

    # --- safety heartbeat ------------------------------------------------------------------
    def _on_safety(self, _key: str, payload: bytes) -> None:
        with self._lock:
            state = self.heartbeat.receive(payload)
            if state is not None and state.stop and not self._latched:
                self._latch(f"safety stop: {state.reason or state.zone}")

    # --- commands (zenoh threads) -----------------------------------------------------------
    def _on_execute(self, payload: bytes) -> Ack:
        try:
            message = decode(GridTrajectory, payload)
        except MessageError as exc:
            return Ack(accepted=False, reason=str(exc))
        with self._lock:
            refusal = self._busy_reason()
            if refusal:
                return Ack(accepted=False, id=message.id, reason=refusal)
            s_now, ds_now = self.grid.read()
            reason, traj = acceptance.check(message, self.model, s_now, ds_now)
            if reason:
                return Ack(accepted=False, id=message.id, reason=reason)
            limits = clock_limits(traj.peak_velocity, traj.max_acceleration, traj.max_jerk)
            self._clock = PathClock(self.cycle_s, limits, rate=self.heartbeat.speed_scale)
            self._active = traj
            self._next_event = 0
            self._pause_requested = self._paused_reported = False
            self._publish_progress("running")
        return Ack(accepted=True, id=message.id)

    def _busy_reason(self) -> str:
        if self.grid.fault:
            return f"fault: {self.grid.fault}; reset first"
        if self._latched:
            return f"protective stop latched ({self._latched}); reset first"
        if self._active is not None:
            return f"busy: trajectory {self._active.id} is executing"
        return self.heartbeat.problem(time.monotonic())

    def _on_stop(self, payload: bytes) -> Ack:
        command = decode_command(payload)
        with self._lock:
            self._latch(f"stop requested{': ' + command.reason if command and command.reason else ''}")
        return Ack(accepted=True)

    def _on_reset(self, payload: bytes) -> Ack:
        if decode_command(payload) is None:
            return Ack(accepted=False, reason="malformed reset command")
        with self._lock:
            if self._active is not None:
                return Ack(accepted=False, reason="still stopping; reset when the grid stands still")
            cause = self.heartbeat.problem(time.monotonic())
            if cause:
                return Ack(accepted=False, reason=f"cause persists: {cause}")
            self._latched = ""
            self.grid.clear_fault()
        return Ack(accepted=True)

    def _on_pause(self, payload: bytes) -> Ack:
        with self._lock:
            if self._active is None:
                return Ack(accepted=False, reason="nothing is executing")
            self._pause_requested = True
            return Ack(accepted=True, id=self._active.id)

    def _on_resume(self, payload: bytes) -> Ack:
        with self._lock:
            if self._active is None or not self._pause_requested:
                return Ack(accepted=False, reason="not paused")
            if self._latched:
                return Ack(accepted=False, reason=f"protective stop latched ({self._latched})")
            self._pause_requested = self._paused_reported = False
            self._publish_progress("running")
            return Ack(accepted=True, id=self._active.id)

    def _latch(self, reason: str) -> None:
        if not self._latched:
            self._latched = reason

    # --- the control loop ------------------------------------------------------------------
    def _loop(self) -> None:
        state_every = max(1, round(self.rate_hz / GRID_STATE_RATE_HZ))
        progress_every = max(1, round(self.rate_hz / PROGRESS_RATE_HZ))

        def cycle(tick: int) -> None:
            with self._lock:
                self._step()
                if tick % state_every == 0:
                    self._publish_state()
                if tick % progress_every == 0 and self._active is not None:
                    self._publish_progress("paused" if self._paused_reported else "running")

        run_paced(self.cycle_s, cycle, lambda: self._running)

    def _step(self) -> None:
        """One control cycle (lock held)."""
        cause = self.heartbeat.problem(time.monotonic())
        if cause and self.heartbeat.seen:
            self._latch(cause)
        traj, clock = self._active, self._clock
        zeros = np.zeros_like(self._hold)
        if traj is None:
            self.grid.servo(self._hold, zeros, zeros)
            return
        if traj.start_at is not None and time.time() < traj.start_at and not self._latched:
            self.grid.servo(traj.stroke[0], zeros, zeros)  # accepted, waiting for the common start
            return
        halt = bool(self._latched) or self._pause_requested or bool(self.grid.fault)
        clock.tick(0.0 if halt else self.heartbeat.speed_scale)
        s, d1, d2 = sample_at(traj.dt, traj.stroke, traj.velocity, traj.acceleration, clock.s)
        self.grid.servo(s, d1 * clock.rate, d2 * clock.rate**2 + d1 * clock.rate_dot)
        while self._next_event < len(traj.suction) and traj.suction[self._next_event][0] * traj.dt <= clock.s + 1e-9:
            _, cups, on = traj.suction[self._next_event]
            self.grid.set_suction(cups, on)
            self._next_event += 1
        if self.grid.fault:
            self._hold = self.grid.read()[0]
            self._finish("failed", f"fault: {self.grid.fault}")
        elif clock.s >= traj.duration - 1e-9:
            self._hold = traj.stroke[-1].copy()
            self._finish("succeeded", "")
        elif clock.stopped and self._latched:
            self._hold = s
            self._finish("aborted", self._latched)
        elif clock.stopped and self._pause_requested and not self._paused_reported:
            self._paused_reported = True
            self._publish_progress("paused", "paused on request")

    def _finish(self, status: str, reason: str) -> None:
        self._publish_progress(status, reason)
        self._active, self._clock = None, None

    def _mode(self) -> str:
        if self.grid.fault:
            return "fault"
        if self._active is not None:
            if self._latched:
                return "stopping"
            return "paused" if self._paused_reported else "running"
        return "protective_stop" if self._latched else "idle"

    def _state_reason(self, mode: str) -> str:
        if mode == "fault":
            return self.grid.fault
        if mode in ("stopping", "protective_stop"):
            return self._latched
        if mode == "paused":
            return "paused on request"
        if mode == "running" and self._active.start_at is not None and time.time() < self._active.start_at:
            return f"waiting to start at {self._active.start_at:.3f}"
        if not self.heartbeat.seen:
            return "waiting for the safety heartbeat"
        return ""

    def _publish_state(self) -> None:
        s, ds = self.grid.read()
        self._state_seq += 1
        mode = self._mode()
        self._state_pub.put(GridState(
            seq=self._state_seq, rows=self.model.rows, cols=self.model.cols, stroke=s.tolist(), velocity=ds.tolist(),
            suction=[bool(x) for x in self.grid.suction], mode=mode,
            speed_scale=float(self._clock.rate if self._clock is not None else 0.0),
            trajectory_id=self._active.id if self._active is not None else None, reason=self._state_reason(mode),
        ))

    def _publish_progress(self, status: str, reason: str = "") -> None:
        traj = self._active
        if traj is None:
            return
        index = traj.samples if status == "succeeded" else min(int(self._clock.s / traj.dt) if self._clock else 0, traj.samples)
        self._progress_seq += 1
        self._progress_pub.put(Progress(seq=self._progress_seq, id=traj.id, index=index, total=traj.samples,
                                        status=status, reason=reason))
