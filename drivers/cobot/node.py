"""The cobot driver's protocol side: commands, acceptance, the control loop, fail-safe stops.

Backend-independent: it drives any object with ``joint_names``, ``read()``, ``servo(q, dq, ddq)``,
``fault`` and ``clear_fault()`` (the sim arm, or a real arm's servo interface). One control
thread owns the motion; zenoh callbacks only change requests under a lock and answer at once.

Fail-safe rules (PROTOCOL.md): a missing heartbeat (past ``safety_timeout_s``), a safety stop
or a ``stop`` command latch a protective stop — the arm decelerates along its path with a
jerk-limited ramp of the path clock and holds; only ``reset`` clears the latch, and only when
the cause is gone. After a *safety* stop the interrupted trajectory is kept, held at its stop
point: once reset, ``resume`` continues it from there (``stop`` or a new ``execute`` after
``stop`` discards it). A ``stop`` command ends the trajectory (aborted).
"""

from __future__ import annotations

import threading
import time
from collections import deque

import numpy as np

from drapecell.core.bus import Bus
from drapecell.core.errors import MessageError
from drapecell.core.limits import COBOT_CONTROL_RATE_HZ, COBOT_STATE_RATE_HZ, PROGRESS_RATE_HZ, SAFETY_TIMEOUT_S
from drapecell.core.messages import (
    Ack, CobotState, JointTrajectory, Progress, SafetyState, alive_key, decode, device_key, safety_state_key,
)
from drapecell.core.motion.trajectory import Trajectory
from drapecell.core.robot import RobotModel, pose_to_wire

from drapecell.core.motion.time_scaling import PathClock, clock_limits, sample_at
from ..protocol_parts import HeartbeatWatch, MotionGate, decode_command, run_paced
from . import acceptance


class CobotNode:
    def __init__(self, bus: Bus, cell: str, name: str, arm, robot: RobotModel,
                 *, safety_timeout_s: float = SAFETY_TIMEOUT_S, rate_hz: float = COBOT_CONTROL_RATE_HZ,
                 sim_speed: int = 1) -> None:
        self.bus, self.cell, self.name, self.arm, self.robot = bus, cell, name, arm, robot
        # a simulated arm may run faster than real time: this many control cycles per wall cycle
        # (safety timing — heartbeat age, stale commands — stays in wall-clock time)
        self.sim_speed = max(1, int(sim_speed))
        self.safety_timeout_s = safety_timeout_s
        self.cycle_s = 1.0 / rate_hz
        self._lock = threading.RLock()
        self.heartbeat = HeartbeatWatch(safety_timeout_s)
        self.gate = MotionGate(self.heartbeat, "arm")
        self._active: Trajectory | None = None
        self._start_at: float | None = None  # UNIX time the active trajectory starts (None: at once)
        self._clock: PathClock | None = None
        q, _ = arm.read()
        self._hold = q
        self._ref = (q.copy(), np.zeros_like(q), np.zeros_like(q))
        self._state_seq = 0
        self._progress_seq = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self.tick_lateness_s: deque[float] = deque(maxlen=100_000)  # for the benchmark
        self._handles: list = []

    # --- keys ------------------------------------------------------------------------------
    def _key(self, leaf: str) -> str:
        return device_key(self.cell, "cobot", self.name, leaf)

    # --- lifecycle -------------------------------------------------------------------------
    def start(self) -> None:
        # Warm every code path the loop uses before the loop runs: a first call that imports or
        # builds something must not stall a 500 Hz loop past the heartbeat timeout.
        pose_to_wire(self.robot.fk(self._hold))
        decode(SafetyState, SafetyState(seq=0, speed_scale=1.0, stop=False, zone="clear",
                                        separation_required=0.0).model_dump_json().encode())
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
        self._thread = threading.Thread(target=self._loop, name=f"cobot-{self.name}", daemon=True)
        self._thread.start()
        self._handles.append(self.bus.token(alive_key(self.cell, "cobot", self.name)))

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
        with self._lock:
            self._publish_state()  # the last word: where the arm came to rest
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
            message = decode(JointTrajectory, payload)
        except MessageError as exc:
            return Ack(accepted=False, reason=str(exc))
        with self._lock:
            refusal = self.gate.busy_reason(self.arm.fault, self._active.id if self._active is not None else None)
            if refusal:
                return Ack(accepted=False, id=message.id, reason=refusal)
            q_now, dq_now = self.arm.read()
            reason, traj = acceptance.check(message, self.robot.limits, q_now, dq_now)
            if reason:
                return Ack(accepted=False, id=message.id, reason=reason)
            limits = clock_limits(np.max(np.abs(traj.dq), axis=0), traj.limits.max_acceleration, traj.limits.max_jerk)
            self._clock = PathClock(traj.dt, limits, rate=self.heartbeat.speed_scale)
            self._active = traj
            self._start_at = message.start_at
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
            if not self.arm.clear_fault():  # a real arm may refuse (its controller's own rules)
                return Ack(accepted=False, reason=f"the arm did not clear its fault: {self.arm.fault}")
            if self._active is None:  # a fault braked the arm where it was, not at the last reference
                self._hold = self.arm.read()[0]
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
        rate_hz = 1.0 / self.cycle_s  # the backend's control rate (500 Hz sim and e-Series, 125 Hz CB3)
        state_every = max(1, round(rate_hz / COBOT_STATE_RATE_HZ))
        progress_every = max(1, round(rate_hz / PROGRESS_RATE_HZ))

        def cycle(tick: int) -> None:
            with self._lock:
                for _ in range(self.sim_speed):
                    self._step()
                if tick % state_every == 0:
                    self._publish_state()
                if tick % progress_every == 0 and self._active is not None:
                    self._publish_progress("paused" if self.gate.paused_reported else "running", self.gate.held_reason)

        # a backend with its own period timer (ur-rtde's initPeriod/waitPeriod) paces the loop itself
        pace = getattr(self.arm, "run_paced", run_paced)
        pace(self.cycle_s, cycle, lambda: self._running, self.tick_lateness_s.append)

    def _step(self) -> None:
        """One control cycle (lock held)."""
        self.gate.watch()
        if self._active is None:
            self.arm.servo(self._hold, np.zeros_like(self._hold), np.zeros_like(self._hold))
            return
        traj, clock = self._active, self._clock
        if self._start_at is not None and time.time() < self._start_at and not self.gate.latched:
            self.arm.servo(traj.q[0], np.zeros_like(self._hold), np.zeros_like(self._hold))  # waiting for the common start
            return
        scale = 0.0 if self.gate.halted(self.arm.fault) else self.heartbeat.speed_scale
        clock.tick(scale)
        q, d1, d2 = sample_at(traj.dt, traj.q, traj.dq, traj.ddq, clock.s)
        self._ref = (q, d1 * clock.rate, d2 * clock.rate**2 + d1 * clock.rate_dot)
        self.arm.servo(*self._ref)
        if self.arm.fault:
            self._finish("failed", f"fault: {self.arm.fault}")
        elif clock.s >= traj.duration - 1e-9:
            self._hold = traj.q[-1].copy()
            self._finish("succeeded", "")
        else:
            settled = self.gate.settle(clock.stopped)
            if settled == "aborted":
                self._hold = q
                self._finish("aborted", self.gate.latched)
            elif settled == "held":  # on the path: resumable after reset (safety) or resume (pause)
                self._publish_progress("paused", self.gate.held_reason)
                self._publish_state()  # a mode change is published at once, not at the next state period

    def _finish(self, status: str, reason: str) -> None:
        self._publish_progress(status, reason)
        self._active, self._clock = None, None
        self._publish_state()

    def _mode(self) -> str:
        return self.gate.mode(self.arm.fault, self._active is not None, self._clock is not None and self._clock.stopped)

    def _state_reason(self, mode: str) -> str:
        return self.gate.state_reason(mode, self.arm.fault)

    def _publish_state(self) -> None:
        q, dq = self.arm.read()
        self._state_seq += 1
        mode = self._mode()
        self._state_pub.put(CobotState(
            seq=self._state_seq, joint_names=list(self.arm.joint_names), q=q.tolist(), dq=dq.tolist(),
            tcp=pose_to_wire(self.robot.fk(q)), mode=mode,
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
