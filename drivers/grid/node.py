"""The grid driver's protocol side: commands, acceptance, the control loop, fail-safe stops.

Backend-independent, like the cobot node: it drives any object with ``read()``, ``servo(s, ṡ, s̈)``,
``set_suction(cups, on)``, ``suction``, ``fault`` and ``clear_fault()``. One control thread owns
the motion; zenoh callbacks only change requests under a lock and answer at once.

Fail-safe rules (PROTOCOL.md, ``protocol_parts.MotionGate``, the same as the arm's): a missing
heartbeat (past ``safety_timeout_s``), a safety stop or a ``stop`` command latch a protective
stop — every actuator decelerates along the planned profiles with one jerk-limited ramp of the
path clock (so the cups keep their relative shape and the interlinks hold) and holds; valves
keep their state (a held ply is not dropped). Only ``reset`` clears the latch, and only when the
cause is gone. After a *safety* stop the trajectory is kept, held where it stopped: once reset,
``resume`` continues it; a ``stop`` command ends it (aborted).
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

from ..protocol_parts import HeartbeatWatch, MotionGate, decode_command, run_paced
from . import acceptance


class GridNode:
    def __init__(self, bus: Bus, cell: str, name: str, grid, model: GridModel,
                 *, safety_timeout_s: float = SAFETY_TIMEOUT_S, rate_hz: float = GRID_CONTROL_RATE_HZ) -> None:
        self.bus, self.cell, self.name, self.grid, self.model = bus, cell, name, grid, model
        self.safety_timeout_s = safety_timeout_s
        self.cycle_s = 1.0 / rate_hz
        self.rate_hz = rate_hz
        self._lock = threading.RLock()
        self.heartbeat = HeartbeatWatch(safety_timeout_s)
        self.gate = MotionGate(self.heartbeat, "grid")
        self._active: acceptance.Accepted | None = None
        self._clock: PathClock | None = None
        self._next_event = 0
        s, _ = grid.read()
        self._hold = s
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
            self.gate.latch("driver shutting down", by_command=True)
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
            if self.gate.on_safety(self.heartbeat.receive(payload)):
                self._publish_state()  # react now, not at the next cycle, and tell everyone at once

    # --- commands (zenoh threads) -----------------------------------------------------------
    def _on_execute(self, payload: bytes) -> Ack:
        try:
            message = decode(GridTrajectory, payload)
        except MessageError as exc:
            return Ack(accepted=False, reason=str(exc))
        with self._lock:
            refusal = self.gate.busy_reason(self.grid.fault, self._active.id if self._active is not None else None)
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
            self.gate.started()
            self._publish_progress("running")
        return Ack(accepted=True, id=message.id)

    def _on_stop(self, payload: bytes) -> Ack:
        with self._lock:
            self.gate.stop_requested(decode_command(payload))
            self._publish_state()
        return Ack(accepted=True)

    def _on_reset(self, payload: bytes) -> Ack:
        if decode_command(payload) is None:
            return Ack(accepted=False, reason="malformed reset command")
        with self._lock:
            refusal = self.gate.reset(self._active is not None, self._clock is not None and self._clock.stopped)
            if refusal:
                return Ack(accepted=False, reason=refusal)
            if not self.grid.clear_fault():  # a real tool's controller may refuse (its cause persists)
                return Ack(accepted=False, reason=f"fault persists: {self.grid.fault}")
            if self._active is None:  # a fault braked the tool where it was, not at the last reference
                self._hold = self.grid.read()[0]
        return Ack(accepted=True)

    def _on_pause(self, payload: bytes) -> Ack:
        with self._lock:
            refusal = self.gate.pause(self._active is not None)
            return Ack(accepted=False, reason=refusal) if refusal else Ack(accepted=True, id=self._active.id)

    def _on_resume(self, payload: bytes) -> Ack:
        with self._lock:
            refusal = self.gate.resume(self._active is not None)
            if refusal:
                return Ack(accepted=False, reason=refusal)
            self._publish_progress("running")
            return Ack(accepted=True, id=self._active.id)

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
                    self._publish_progress("paused" if self.gate.paused_reported else "running", self.gate.held_reason)

        run_paced(self.cycle_s, cycle, lambda: self._running)

    def _step(self) -> None:
        """One control cycle (lock held)."""
        self.gate.watch()
        traj, clock = self._active, self._clock
        zeros = np.zeros_like(self._hold)
        if traj is None:
            self.grid.servo(self._hold, zeros, zeros)
            return
        if traj.start_at is not None and time.time() < traj.start_at and not self.gate.latched:
            self.grid.servo(traj.stroke[0], zeros, zeros)  # accepted, waiting for the common start
            return
        clock.tick(0.0 if self.gate.halted(self.grid.fault) else self.heartbeat.speed_scale)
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
        else:
            settled = self.gate.settle(clock.stopped)
            if settled == "aborted":
                self._hold = s
                self._finish("aborted", self.gate.latched)
            elif settled == "held":  # where it stopped: resumable after reset (safety) or resume (pause)
                self._publish_progress("paused", self.gate.held_reason)
                self._publish_state()

    def _finish(self, status: str, reason: str) -> None:
        self._publish_progress(status, reason)
        self._active, self._clock = None, None

    def _mode(self) -> str:
        return self.gate.mode(self.grid.fault, self._active is not None, self._clock is not None and self._clock.stopped)

    def _state_reason(self, mode: str) -> str:
        if mode == "running" and self._active.start_at is not None and time.time() < self._active.start_at:
            return f"waiting to start at {self._active.start_at:.3f}"
        return self.gate.state_reason(mode, self.grid.fault)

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
