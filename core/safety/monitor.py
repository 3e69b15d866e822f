"""``safety_monitor``: the background skill that watches people and the robot for the whole run.

Speed and separation monitoring (core.safety.ssm) on the distance between every person reported on
``perception/humans`` — by any detector, including the depth-camera detector the runtime starts
beside the monitor for each ``camera:<name>`` source (core.safety.camera_detector) — and
every arm's capsule skeleton (from the arms' own state streams),
plus a TCP speed cap for contact tools when someone is close enough to be touched (power and
force limiting). It publishes ``SafetyState`` at 100 Hz — the cell's heartbeat — and at once
whenever a new detection changes the verdict, so a stop reaches the drivers without waiting
for the next tick. A configured person source that falls silent stops the cell.

The runtime starts it as its own process (``python -m drapecell.core.safety.monitor``) before
any motion and watches it directly; no plugin or recipe can turn it off. This is monitoring
software, not a certified safety function.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.errors import DrapecellError, MessageError
from drapecell.core.limits import HEARTBEAT_RATE_HZ, PERSON_SOURCE_TIMEOUT_S
from drapecell.core.messages import (
    CobotState,
    Humans,
    SafetyState,
    alive_key,
    decode,
    humans_key,
    safety_state_key,
)
from drapecell.core.realtime import claim_realtime
from drapecell.core.robot import RobotModel, load_robot
from drapecell.core.safety.people import distance_to_robot, skeleton_speed
from drapecell.core.safety.ssm import SsmParams, judge, tuned

SPEED_PROBE_S = 1e-3  # skeleton velocity by a small step along the reported joint velocities
# once the runtime that started it vanished, the monitor says "stop" this long, then exits unless
# the runtime's token is back (a stalled runtime: the cell stays stopped, the run ends with the
# reason): every driver latches at the first stop (and ends with the runtime itself); a monitor
# left running would be an orphan of a run nobody supervises
RUNTIME_LOST_STOP_S = 0.5


@dataclass
class MonitorConfig:
    """What the runtime tells the monitor (JSON): the cell, its arms, the tool, the tuning."""

    cell: str
    robot: str = "ur10"
    T_flange_tcp: list[float] = field(default_factory=lambda: np.eye(4).ravel().tolist())
    contact_tool: bool = False
    contact_tcp_speed_m_s: float = 0.25
    # every working point of the tool in the flange frame (a combined tool's faces): the contact cap
    # holds for the fastest of them, whichever face is at work; empty: the TCP of T_flange_tcp
    tcp_points_flange: list[list[float]] = field(default_factory=list)
    ssm: dict = field(default_factory=dict)  # overrides of SsmParams (floors enforced)
    person_sources: list[str] = field(default_factory=list)  # sensor names that must keep reporting
    # the liveliness token of the runtime that started this monitor ('' = none to watch): once seen,
    # its loss (the runtime died or hung past its lease) stops the cell for good
    runtime_alive: str = ""

    @classmethod
    def from_json(cls, text: str) -> "MonitorConfig":
        return cls(**json.loads(text))


def fastest_point_speed(flange_robot: RobotModel, points_flange: np.ndarray, q: np.ndarray, dq: np.ndarray) -> float:
    """The largest speed [m/s] of points fixed to the flange (``flange_robot``: the bare arm) at
    joint positions ``q`` and velocities ``dq``, by a small step along ``dq``."""
    a, b = flange_robot.fk(q), flange_robot.fk(q + dq * SPEED_PROBE_S)
    moved = (points_flange @ b[:3, :3].T + b[:3, 3]) - (points_flange @ a[:3, :3].T + a[:3, 3])
    return float(np.linalg.norm(moved, axis=1).max() / SPEED_PROBE_S)


class SafetyMonitor:
    def __init__(self, bus: Bus, config: MonitorConfig) -> None:
        self.bus, self.config = bus, config
        self.params: SsmParams = tuned(**config.ssm)
        base = load_robot(config.robot)
        self.robot = RobotModel(base.name, base.urdf, T_flange_tcp=np.asarray(config.T_flange_tcp).reshape(4, 4))
        self._flange = RobotModel(base.name, base.urdf)
        self._tcp_points = np.asarray(config.tcp_points_flange, dtype=float).reshape(-1, 3)
        self._lock = threading.Lock()
        self._arms: dict[str, CobotState] = {}
        self._people: dict[str, tuple[float, np.ndarray]] = {}  # sensor → (arrival, points)
        self._seq = 0
        self._last_stop = False
        self._started = time.monotonic()
        self._runtime_seen = False
        self.runtime_lost = ""  # why the cell stays stopped: the runtime that ran it is gone
        self._runtime_lost_at = 0.0  # monotonic [s]
        self._runtime_present = False  # its token is there now (back after a stall: stay, stopped)
        self._publisher = bus.publisher(safety_state_key(config.cell), urgent=True)
        self._handles = [
            bus.subscribe(f"drapecell/{config.cell}/cobot/*/state", self._on_arm),
            bus.subscribe(humans_key(config.cell), self._on_humans),
        ]
        if config.runtime_alive:
            self._handles.append(bus.watch_alive(config.runtime_alive, self._on_runtime))

    def _on_runtime(self, _key: str, alive: bool) -> None:
        """The runtime's liveliness: its loss mid-run means nobody supervises the motion any more
        (it was killed, or hangs): stop, and stay stopped until this monitor is ended."""
        with self._lock:
            self._runtime_present = alive
            if alive:
                self._runtime_seen = True
                return
            if self._runtime_seen and not self.runtime_lost:
                self.runtime_lost = "the runtime vanished (its liveliness token was withdrawn or its lease expired)"
                self._runtime_lost_at = time.monotonic()
                print(f"safety monitor: {self.runtime_lost}: stopping the cell", flush=True)
                self._evaluate_and_publish(urgent=True)

    def _on_arm(self, key: str, payload: bytes) -> None:
        try:
            state = decode(CobotState, payload)
        except MessageError:
            return
        with self._lock:
            self._arms[key.split("/")[-2]] = state

    def _on_humans(self, _key: str, payload: bytes) -> None:
        try:
            humans = decode(Humans, payload)
        except MessageError:
            return
        points = [p for person in humans.people for p in person.points]
        with self._lock:
            self._people[humans.sensor] = (time.monotonic(), np.asarray(points, dtype=float).reshape(-1, 3))
            self._evaluate_and_publish(urgent=True)

    def _evaluate_and_publish(self, urgent: bool = False) -> None:
        """Judge the present situation and publish it (lock held). ``urgent``: only if it got stricter."""
        state = self.evaluate()
        if urgent and not (state.stop and not self._last_stop):
            return
        self._last_stop = state.stop
        self._seq += 1
        state.seq = self._seq
        self._publisher.put(state)

    def _tcp_speed(self, q: np.ndarray, dq: np.ndarray, now_skeleton: np.ndarray, later: np.ndarray) -> float:
        """The fastest working point's speed (the skeleton's TCP when none are configured)."""
        if not len(self._tcp_points):
            return float(np.linalg.norm(later[-1] - now_skeleton[-1]) / SPEED_PROBE_S)
        return fastest_point_speed(self._flange, self._tcp_points, q, dq)

    def evaluate(self) -> SafetyState:
        now = time.monotonic()
        if self.runtime_lost:
            return SafetyState(
                seq=0, speed_scale=0.0, stop=True, zone="protective", min_distance=None, separation_required=0.0, reason=self.runtime_lost
            )
        for sensor in self.config.person_sources:
            arrived = self._people.get(sensor, (self._started, None))[0]
            if now - arrived > PERSON_SOURCE_TIMEOUT_S:
                return SafetyState(
                    seq=0,
                    speed_scale=0.0,
                    stop=True,
                    zone="protective",
                    min_distance=None,
                    separation_required=0.0,
                    reason=f"person detection {sensor!r} silent for {now - arrived:.2f} s",
                )
        points = [pts for arrived, pts in self._people.values() if now - arrived <= PERSON_SOURCE_TIMEOUT_S and len(pts)]
        people = np.vstack(points) if points else np.zeros((0, 3))
        distance, speed, tcp_speed, applied = None, 0.0, 0.0, 1.0
        for arm in self._arms.values():
            q, dq = np.asarray(arm.q), np.asarray(arm.dq)
            now_skeleton = self.robot.body_points(q)
            later = self.robot.body_points(q + dq * SPEED_PROBE_S)
            speed = max(speed, skeleton_speed(now_skeleton, later, SPEED_PROBE_S))
            tcp_speed = max(tcp_speed, self._tcp_speed(q, dq, now_skeleton, later))
            applied = min(applied, arm.speed_scale) if arm.mode == "running" else applied
            if len(people):
                d = distance_to_robot(now_skeleton, people)
                distance = d if distance is None else min(distance, d)
        if not self._arms and len(people):
            distance = None  # no arm reported yet: nothing to separate from
        verdict = judge(self.params, distance, speed)
        scale, reason = verdict.speed_scale, verdict.reason
        if verdict.zone == "reduced" and self.config.contact_tool and tcp_speed > 1e-6 and applied > 1e-6:
            planned = tcp_speed / applied  # what the TCP would do at full scale
            cap = self.config.contact_tcp_speed_m_s / planned
            if cap < scale:
                scale, reason = cap, reason + f"; contact tool capped at {self.config.contact_tcp_speed_m_s:.2f} m/s"
        if not self.config.person_sources and not self._people:
            reason = "no person detection configured: the cell must be guarded (fenced) by other means"
        return SafetyState(
            seq=0,
            speed_scale=float(max(0.0, min(1.0, scale))),
            stop=verdict.stop,
            zone=verdict.zone,
            min_distance=distance,
            separation_required=verdict.separation_required_m,
            reason=reason,
        )

    def run(self, stop: threading.Event) -> None:
        token = self.bus.token(alive_key(self.config.cell, "safety", "monitor"))
        period = 1.0 / HEARTBEAT_RATE_HZ
        next_at = time.perf_counter()
        try:
            while not stop.is_set():
                with self._lock:
                    self._evaluate_and_publish()
                    if self.runtime_lost and not self._runtime_present and time.monotonic() - self._runtime_lost_at >= RUNTIME_LOST_STOP_S:
                        print(f"safety monitor: said stop for {RUNTIME_LOST_STOP_S:.1f} s since the runtime vanished: exiting", flush=True)
                        return
                next_at += period
                stop.wait(max(0.0, next_at - time.perf_counter()))
        finally:
            token.close()
            for handle in self._handles:
                handle.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m drapecell.core.safety.monitor", description=__doc__.splitlines()[0])
    parser.add_argument("--config", required=True, type=Path, help="monitor config (JSON) written by the runtime")
    parser.add_argument("--connect", action="append", default=[], help="endpoint to dial (repeatable)")
    parser.add_argument("--zenoh", type=Path, default=None, help="zenoh config of a real cell")
    args = parser.parse_args(argv)
    from drapecell.core.processes import die_with_parent

    ends_with = die_with_parent()  # started by a runtime: never outlive it
    try:
        config = MonitorConfig.from_json(args.config.read_text())
        scheduling = claim_realtime()
        settings = (
            BusSettings.loopback(connect=args.connect)
            if args.zenoh is None
            else BusSettings(config_file=args.zenoh, connect=args.connect, listen=[])
        )
        with Bus.open(settings) as bus:
            monitor = SafetyMonitor(bus, config)
            print(
                f"safety monitor on cell {config.cell!r}: {scheduling}; sources {config.person_sources or 'none'}; "
                f"{monitor.params}{'; ' + ends_with if ends_with else ''}",
                flush=True,
            )
            stop = threading.Event()
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, lambda *_: stop.set())
            monitor.run(stop)
            if monitor.runtime_lost:  # its session's hub hangs: closing would wait for it
                from drapecell.core.processes import leave_at_once

                leave_at_once(0)
    except (DrapecellError, ValueError, OSError, TypeError) as exc:
        print(f"error: safety monitor: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
