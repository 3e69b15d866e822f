"""Pieces every driver node shares: the safety-heartbeat watch, the fail-safe gate, command
decoding, loop pacing, and ``DeviceNode`` — the protocol side of a moving device (arm or grid).

Each kind of device has its own node (what it checks and executes differs), but the fail-safe
rules around it are one contract (docs/protocol.md), so they are written once, here.
"""

from __future__ import annotations

import json
import os
import sys
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from drapecell.core.errors import MessageError
from drapecell.core.limits import COMMAND_STALE_S, PROGRESS_RATE_HZ, REPLAY_WINDOW_S
from drapecell.core.messages import (
    CLOCK_SKEW_REPORT_S,
    Ack,
    Command,
    Progress,
    SafetyState,
    alive_key,
    decode,
    device_key,
    safety_state_key,
)

SKEW_WINDOW = 200  # heartbeats (2 s at 100 Hz) over which the clock offset is estimated
REMEMBERED_IDS = 100_000  # trajectory ids kept for the replay rule (far more than 2 s of commands)
PERSISTED_IDS = 1_000  # of them, the newest written for the next process (a restart within the window)
STATE_DIR_ENV = "DRAPECELL_STATE_DIR"  # where drivers keep what must survive their restart


class HeartbeatWatch:
    """The safety heartbeat as a driver sees it: the last ``SafetyState``, when it arrived, the
    largest interval between arrivals (the driver's own view of heartbeat jitter) and the offset
    between the monitor's clock and this host's.

    Not thread-safe on its own: the node calls it under the node's lock.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_s = timeout_s
        self.state: SafetyState | None = None
        self.arrived: float | None = None  # monotonic
        self.gap_s: float | None = None  # largest interval between arrivals since ``take_gap`` [s]
        self._offsets: deque[float] = deque(maxlen=SKEW_WINDOW)

    @property
    def seen(self) -> bool:
        return self.arrived is not None

    @property
    def speed_scale(self) -> float:
        return 0.0 if self.state is None else self.state.speed_scale

    @staticmethod
    def parse(payload: bytes) -> SafetyState | None:
        """A publication's SafetyState; None when malformed (no heartbeat: the timeout will stop the
        device). Called before the node's lock is taken, so parsing never waits for it."""
        try:
            return decode(SafetyState, payload)
        except MessageError:
            return None

    def receive(self, payload: bytes) -> SafetyState | None:
        """Take a publication (parse and ``take`` in one, for callers without a lock to spare)."""
        return self.take(self.parse(payload), time.monotonic(), time.time())

    def take(self, state: SafetyState | None, arrived: float, wall: float) -> SafetyState | None:
        """A parsed publication that arrived at monotonic ``arrived`` (wall clock ``wall``)."""
        if state is None:
            return None
        if self.arrived is not None:
            gap = arrived - self.arrived
            self.gap_s = gap if self.gap_s is None else max(self.gap_s, gap)
        self._offsets.append(wall - state.t)
        self.state, self.arrived = state, arrived
        return state

    def take_gap(self) -> float | None:
        """The largest arrival interval since the last call (for the next state message), then restart."""
        gap, self.gap_s = self.gap_s, None
        return gap

    @property
    def clock_offset_s(self) -> float | None:
        """This host's clock minus the monitor's [s], as far as the heartbeats show it: the smallest
        receive − send difference over the last ``SKEW_WINDOW`` heartbeats (transport delay only
        adds, so the smallest is the closest). None before the first heartbeat."""
        return min(self._offsets) if self._offsets else None

    def skew_problem(self) -> str:
        """'' unless the clocks differ by more than ``CLOCK_SKEW_REPORT_S`` (then commands' times mean
        little: stale or future ones may be refused, or let through, wrongly)."""
        offset = self.clock_offset_s
        if offset is None or abs(offset) <= CLOCK_SKEW_REPORT_S:
            return ""
        return (
            f"clock skew: this host's clock is {offset:+.3f} s from the safety monitor's "
            f"(more than {CLOCK_SKEW_REPORT_S:.2f} s; synchronise the hosts' clocks, e.g. with PTP or NTP)"
        )

    def problem(self, now: float) -> str:
        """'' while the heartbeat is fresh and says go; otherwise why the device must not move."""
        if self.arrived is None:
            return "no safety heartbeat received yet"
        age = now - self.arrived
        if age > self.timeout_s:
            return f"safety heartbeat missing for {age:.3f} s (timeout {self.timeout_s:.3f} s)"
        if self.state.stop:
            return f"safety stop: {self.state.reason or self.state.zone}"
        return ""


@dataclass
class MotionGate:
    """Whether a device may move and why not: the latch, pause and hold rules of docs/protocol.md.

    A *safety* stop (the heartbeat missing, or the monitor saying stop) latches and holds the
    trajectory where the jerk-limited ramp brought it to rest: after ``reset`` (only once the
    cause is gone) a ``resume`` continues it from there, so a fail-safe stop costs a pause, not the
    step. A ``stop`` command latches too but ends the trajectory (aborted). Arm and grid obey the
    same rules; before they were written once per driver and the grid ended every stop aborted.
    Not thread-safe on its own: the node calls it under the node's lock.
    """

    heartbeat: HeartbeatWatch
    device: str  # "arm" or "grid", for the refusals a person reads
    latched: str = ""  # why a protective stop is latched ('' = not latched)
    by_command: bool = False  # a stop command discards the trajectory; a safety stop holds it
    pause_requested: bool = False  # on request, or held after a safety stop until resumed
    paused_reported: bool = False  # the device stands still on its path and has said so

    def latch(self, reason: str, *, by_command: bool = False) -> None:
        if not self.latched:
            self.latched = reason
        self.by_command = self.by_command or by_command

    def stop_requested(self, command: Command | None) -> None:
        """A ``stop`` command (its payload decoded, None if malformed: a stop is never refused)."""
        self.latch(f"stop requested{': ' + command.reason if command and command.reason else ''}", by_command=True)

    def watch(self) -> None:
        """Each control cycle: a heartbeat gap latches (once a heartbeat was ever seen)."""
        cause = self.heartbeat.problem(time.monotonic())
        if cause and self.heartbeat.seen:
            self.latch(cause)

    def on_safety(self, state: SafetyState | None) -> bool:
        """A heartbeat arrived; True when it latched a stop just now (tell everyone at once)."""
        if state is not None and state.stop and not self.latched:
            self.latch(f"safety stop: {state.reason or state.zone}")
            return True
        return False

    def started(self) -> None:
        """A new trajectory was accepted."""
        self.pause_requested = self.paused_reported = False

    def halted(self, fault: str) -> bool:
        """Whether the path clock ramps down this cycle."""
        return bool(self.latched) or self.pause_requested or bool(fault)

    def busy_reason(self, fault: str, active_id: str | None) -> str:
        """Why a new trajectory is refused now ('' = it may be checked)."""
        if fault:
            return f"fault: {fault}; reset first"
        if self.latched:
            return f"protective stop latched ({self.latched}); reset first"
        if active_id is not None:
            held = " is held at a stop; resume it or stop it" if self.pause_requested else " is executing"
            return f"busy: trajectory {active_id}{held}"
        return self.heartbeat.problem(time.monotonic())

    def reset(self, active: bool, stopped: bool) -> str:
        """Clear the latch; the refusal ('' = cleared). A held trajectory then waits for resume."""
        if active and not stopped:
            return f"still stopping; reset when the {self.device} stands still"
        cause = self.heartbeat.problem(time.monotonic())
        if cause:
            return f"cause persists: {cause}"
        self.latched, self.by_command = "", False
        if active:
            self.pause_requested = True
        return ""

    def pause(self, active: bool) -> str:
        if not active:
            return "nothing is executing"
        self.pause_requested = True
        return ""

    def resume(self, active: bool) -> str:
        if self.latched:
            return f"protective stop latched ({self.latched}); reset first"
        if not active or not self.pause_requested:
            return "not paused"
        cause = self.heartbeat.problem(time.monotonic())
        if cause:
            return cause
        self.pause_requested = self.paused_reported = False
        return ""

    def settle(self, stopped: bool) -> str:
        """After a cycle that did not end the trajectory: 'aborted' (a stop command brought it to
        rest), 'held' (a safety stop or a pause just did: report it once), or ''."""
        if stopped and self.latched and self.by_command:
            return "aborted"
        if stopped and (self.latched or self.pause_requested) and not self.paused_reported:
            self.paused_reported = True
            return "held"
        return ""

    @property
    def held_reason(self) -> str:
        return self.latched or ("paused on request" if self.paused_reported else "")

    def mode(self, fault: str, active: bool, stopped: bool) -> str:
        if fault:
            return "fault"
        if active:
            if self.latched:
                return "protective_stop" if stopped else "stopping"
            return "paused" if self.paused_reported else "running"
        return "protective_stop" if self.latched else "idle"

    def state_reason(self, mode: str, fault: str) -> str:
        if mode == "fault":
            return fault
        if mode in ("stopping", "protective_stop"):
            return self.latched
        if mode == "paused":
            return "paused on request"
        if not self.heartbeat.seen:
            return "waiting for the safety heartbeat"
        return ""


def decode_command(payload: bytes) -> Command | None:
    """The payload of stop/reset/pause/resume: empty means a plain command; None if malformed."""
    if not payload:
        return Command()
    try:
        return decode(Command, payload)
    except MessageError:
        return None


def run_paced(
    period_s: float, cycle: Callable[[int], None], running: Callable[[], bool], lateness: Callable[[float], None] = lambda s: None
) -> None:
    """Call ``cycle(tick)`` every ``period_s`` until ``running()`` is false, recording how late each
    tick started; after a long stall (a suspended process) it resynchronises instead of bursting."""
    tick = 0
    next_at = time.perf_counter()
    while running():
        started = time.perf_counter()
        lateness(started - next_at)
        cycle(tick)
        tick += 1
        next_at += period_s
        delay = next_at - time.perf_counter()
        # sleep even when late (0 s): a late loop must still let the zenoh threads take the node's
        # lock between cycles, or an overrunning loop starves the heartbeat callback into a latch
        time.sleep(max(delay, 0.0))
        if delay < -20 * period_s:
            next_at = time.perf_counter()


def command_time_problem(sent: float, now: float) -> str:
    """'' when a command's sender time ``sent`` lies within ``COMMAND_STALE_S`` of ``now`` either
    way; a captured command replayed later is stale, one stamped ahead is refused the same way
    (else it could be replayed until its time came)."""
    age = now - sent
    if not sent == sent or abs(sent) == float("inf"):
        return f"stale: sender time {sent} is not a number"
    if age > COMMAND_STALE_S:
        return f"stale: sent {age:.2f} s ago (limit {COMMAND_STALE_S:.1f} s)"
    if age < -COMMAND_STALE_S:
        return (
            f"stale: sent {-age:.2f} s in the future of this driver's clock (limit {COMMAND_STALE_S:.1f} s; "
            "are the hosts' clocks synchronised?)"
        )
    return ""


def replay_state_path(cell: str, kind: str, name: str) -> Path:
    """Where a driver keeps the trajectory ids it executed, across its restarts: under
    ``$DRAPECELL_STATE_DIR``, else ``$XDG_STATE_HOME/drapecell``, else ``~/.local/state/drapecell``."""
    root = os.environ.get(STATE_DIR_ENV) or str(Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "drapecell")
    return Path(root) / cell / f"{kind}-{name}.executed.json"


class ExecutedIds:
    """Trajectory ids this driver accepted, with their command times: an id runs once within
    ``REPLAY_WINDOW_S`` of its command time, so a captured command replayed while the staleness
    rule would still pass it is refused — by this process and by the next one after a restart.
    Later the same bytes are stale anyway, and the same id stamped anew is a new command: a
    long-running cell runs a reviewed or cached plan (whose trajectory ids are the plan's) again.

    Why a file and not "refuse what predates the driver's start": commands may be stamped up to
    ``COMMAND_STALE_S`` ahead (clocks of two hosts differ), so a command the previous process
    executed can carry a time after the restart; only remembering it refuses it. The newest
    ``PERSISTED_IDS`` (by command time) are written, atomically, at every acceptance: far more
    than the staleness window holds. The write happens outside the node's lock (``persist``, then
    ``remember`` under it): under heavy disk traffic (a multi-GB copy beside the cell) a small
    write and rename was measured to wait up to 1.3 s, and a heartbeat waiting that long on the
    node's lock latches the arm. An id written but then refused stays in the file: the next
    process refuses it within the window, which is the safe side. A file that
    cannot be read (damaged, foreign) is not trusted as "nothing executed": then every command
    stamped before ``COMMAND_STALE_S`` after this start is refused (``not_before``), which no
    command of the previous process can pass. In memory the set is bounded by ``limit``.
    """

    def __init__(self, limit: int = REMEMBERED_IDS, path: Path | None = None, started: float | None = None) -> None:
        self._ids: OrderedDict[str, float] = OrderedDict()
        self._limit = limit
        self.path = path
        self.not_before = -float("inf")  # commands stamped earlier are refused (wall clock) [s]
        self.problem = ""  # why the file was not used ('' = read, or none yet)
        self._written: dict[str, float] = {}  # what the file holds (id → command time)
        self._write_lock = threading.Lock()  # one writer at a time; never the node's lock
        if path is not None:
            self._load(time.time() if started is None else started)

    def _load(self, started: float) -> None:
        try:
            raw = json.loads(self.path.read_text(encoding="utf-8"))
            entries = sorted((float(t), str(i)) for i, t in raw["executed"].items())
        except FileNotFoundError:
            return
        except (OSError, ValueError, TypeError, KeyError, AttributeError) as exc:
            self.problem = f"{self.path}: unreadable ({type(exc).__name__}: {exc})"
            self.not_before = started + COMMAND_STALE_S
            return
        for t, trajectory_id in entries:
            self._ids[trajectory_id] = t
        self._written = {i: t for t, i in entries[-PERSISTED_IDS:]}

    def __contains__(self, trajectory_id: str) -> bool:
        return trajectory_id in self._ids

    def add(self, trajectory_id: str, sent: float = 0.0) -> None:
        """``persist`` then ``remember``: for a caller that holds no lock a heartbeat needs."""
        self.persist(trajectory_id, sent)
        self.remember(trajectory_id, sent)

    def persist(self, trajectory_id: str, sent: float = 0.0) -> None:
        """Write an id about to be accepted, with its command time ``sent``, before it counts
        (OSError when it cannot be: the caller refuses the trajectory rather than run it
        unrecorded). Thread-safe on its own; call it without the node's lock (the disk may wait)."""
        if self.path is None:
            return
        with self._write_lock:
            newest = sorted([*self._written.items(), (trajectory_id, sent)], key=lambda item: item[1])[-PERSISTED_IDS:]
            self.path.parent.mkdir(parents=True, exist_ok=True)
            part = self.path.with_name(f".{self.path.name}.{os.getpid()}")
            part.write_text(json.dumps({"executed": dict(newest)}), encoding="utf-8")
            os.replace(part, self.path)  # the next process reads the old file or the new one, never half
            self._written = dict(newest)

    def remember(self, trajectory_id: str, sent: float = 0.0) -> None:
        """Count an accepted id (under the node's lock, after ``persist``)."""
        self._ids[trajectory_id] = sent
        while len(self._ids) > self._limit:
            self._ids.popitem(last=False)

    def refusal(self, trajectory_id: str, sent: float) -> str:
        """Why ``trajectory_id`` sent at ``sent`` [s, wall clock] must not run ('' = it may, as far
        as replay goes)."""
        before = self._ids.get(trajectory_id)
        if before is not None and abs(sent - before) <= REPLAY_WINDOW_S:
            return (
                f"replay: trajectory {trajectory_id} was already executed by this driver, from a command stamped "
                f"{sent - before:+.3f} s from this one (an id runs once within {REPLAY_WINDOW_S:g} s of its command time)"
            )
        if sent < self.not_before:
            return (
                f"replay: sent before this driver could know what it executed ({self.problem}; commands stamped "
                f"before {self.not_before:.3f} are refused)"
            )
        return ""


class DeviceNode:
    """The protocol side of a device that executes trajectories (arm, grid tool): the commands,
    the replay and clock rules, the control loop and the fail-safe stops, for any backend.

    One control thread owns the motion; zenoh callbacks only change requests under the lock and
    answer at once. A trajectory is decoded and checked *outside* the lock: the heartbeat callback
    takes that lock, and a long trajectory's checks must not delay it (the heartbeat's arrival is
    stamped before the lock is taken, so a delay would show in ``heartbeat_gap_s``).

    A subclass sets ``kind`` and implements ``_decode`` (payload → message), ``_check`` (message,
    device state → reason and what ``_begin`` needs), ``_begin`` (lock held: make it the active
    trajectory), ``_step`` (one control cycle, lock held) and ``_state`` (the state message).
    ``device`` has ``read()``, ``fault`` and ``clear_fault()``.
    """

    kind = ""
    encodings: tuple[str, ...] = ("json",)  # execute payloads this node decodes (told in every state)

    def __init__(
        self, bus, cell: str, name: str, device, *, safety_timeout_s: float, rate_hz: float, state_rate_hz: float, cycles_per_tick: int = 1
    ) -> None:
        self.bus, self.cell, self.name, self.device = bus, cell, name, device
        self.safety_timeout_s = safety_timeout_s
        self.rate_hz = rate_hz  # the backend's control rate [Hz]
        self.cycle_s = 1.0 / rate_hz
        self.state_rate_hz = state_rate_hz
        # a simulated device may run faster than real time: this many control cycles per wall cycle
        # (safety timing — heartbeat age, stale commands — stays in wall-clock time)
        self.cycles_per_tick = max(1, int(cycles_per_tick))
        self._lock = threading.RLock()
        self.heartbeat = HeartbeatWatch(safety_timeout_s)
        self.gate = MotionGate(self.heartbeat, "arm" if self.kind == "cobot" else self.kind)
        self.executed = ExecutedIds(path=replay_state_path(cell, self.kind, name))
        if self.executed.problem:
            print(
                f"{self.kind} {name!r}: replay state {self.executed.problem}: taking no command stamped before "
                f"{self.executed.not_before:.3f}",
                file=sys.stderr,
                flush=True,
            )
        self._accepted = 0  # trajectories accepted so far (a check that raced another acceptance is redone)
        self._active: Any = None  # the trajectory being executed (has id, dt, samples, duration)
        self._clock = None  # its PathClock
        self._state_seq = 0
        self._progress_seq = 0
        self._running = False
        self._thread: threading.Thread | None = None
        self.tick_lateness_s: deque[float] = deque(maxlen=100_000)  # for the benchmark
        self._reported_skew = ""
        self._handles: list = []

    def _key(self, leaf: str) -> str:
        return device_key(self.cell, self.kind, self.name, leaf)

    # --- lifecycle -------------------------------------------------------------------------
    def _warm(self) -> None:
        """Run every code path the loop uses once before it runs: a first call that imports or
        builds something must not stall the loop past the heartbeat timeout."""
        HeartbeatWatch.parse(
            SafetyState(seq=0, speed_scale=1.0, stop=False, zone="clear", separation_required=0.0).model_dump_json().encode()
        )

    def start(self) -> None:
        self._warm()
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
        self._thread = threading.Thread(target=self._loop, name=f"{self.kind}-{self.name}", daemon=True)
        self._thread.start()
        self._handles.append(self.bus.token(alive_key(self.cell, self.kind, self.name)))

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
            self._publish_state()  # the last word: where the device came to rest
        for handle in reversed(self._handles):
            handle.close()

    # --- safety heartbeat ------------------------------------------------------------------
    def _on_safety(self, _key: str, payload: bytes) -> None:
        arrived, wall = time.monotonic(), time.time()  # before the lock: its arrival, not our wait
        state = HeartbeatWatch.parse(payload)
        with self._lock:
            if self.gate.on_safety(self.heartbeat.take(state, arrived, wall)):
                self._publish_state()  # react now, not at the next cycle, and tell everyone at once

    # --- commands (zenoh threads) -----------------------------------------------------------
    def _decode(self, payload: bytes):
        raise NotImplementedError

    def _check(self, message, now: tuple) -> tuple[str, Any]:
        """('' and what ``_begin`` takes) when the device can run ``message`` from ``now`` (its
        ``read()``); else (reason, None). Runs without the lock."""
        raise NotImplementedError

    def _begin(self, message, checked) -> None:
        raise NotImplementedError

    def _refusal(self, trajectory_id: str, sent: float) -> str:
        """Why no trajectory may be accepted now ('' = it may); lock held."""
        return self.executed.refusal(trajectory_id, sent) or self.gate.busy_reason(
            self.device.fault, self._active.id if self._active is not None else None
        )

    def _refusal_since(self, message, accepted_before: int) -> str:
        """``_refusal``, or busy when another trajectory was accepted since ``accepted_before``
        (this one was checked, or its id written, without the lock); lock held."""
        refusal = self._refusal(message.id, message.t)
        if not refusal and self._accepted != accepted_before:
            refusal = "busy: another trajectory was accepted while this one was checked"
        return refusal

    def _on_execute(self, payload: bytes) -> Ack:
        try:
            message = self._decode(payload)
        except MessageError as exc:
            return Ack(accepted=False, reason=str(exc))
        with self._lock:
            refusal = self._refusal(message.id, message.t)
            if refusal:
                return Ack(accepted=False, id=message.id, reason=refusal)
            now, accepted_before = tuple(a.copy() for a in self.device.read()), self._accepted
        reason, checked = self._check(message, now)
        if reason:
            return Ack(accepted=False, id=message.id, reason=reason)
        with self._lock:
            refusal = self._refusal_since(message, accepted_before)
        if refusal:
            return Ack(accepted=False, id=message.id, reason=refusal)
        try:
            self.executed.persist(message.id, message.t)  # not under the lock: the disk may wait
        except OSError as exc:
            return Ack(accepted=False, id=message.id, reason=f"cannot record the trajectory id for the replay rule: {exc}")
        with self._lock:
            refusal = self._refusal_since(message, accepted_before)  # a stop, or this id, may have come meanwhile
            if refusal:
                return Ack(accepted=False, id=message.id, reason=refusal)
            self.executed.remember(message.id, message.t)
            self._begin(message, checked)
            self._accepted += 1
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
            refusal = self._reset_problem() or self.gate.reset(self._active is not None, self._stopped)
            if refusal:
                return Ack(accepted=False, reason=refusal)
            if not self.device.clear_fault():  # a real device may refuse (its controller's own rules)
                return Ack(accepted=False, reason=f"the {self.kind} did not clear its fault: {self.device.fault}")
            self._after_reset()
        return Ack(accepted=True)

    def _reset_problem(self) -> str:
        """A device-specific cause that still holds the latch ('' = none; lock held): the gate
        knows only the heartbeat's."""
        return ""

    def _after_reset(self) -> None:
        """A device-specific step once a reset was accepted (lock held); nothing by default."""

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
        state_every = max(1, round(self.rate_hz / self.state_rate_hz))
        progress_every = max(1, round(self.rate_hz / PROGRESS_RATE_HZ))

        def cycle(tick: int) -> None:
            with self._lock:
                for _ in range(self.cycles_per_tick):
                    self._step()
                if tick % state_every == 0:
                    self._publish_state()
                if tick % progress_every == 0 and self._active is not None:
                    self._publish_progress("paused" if self.gate.paused_reported else "running", self.gate.held_reason)

        # a backend with its own period timer (ur-rtde's initPeriod/waitPeriod) paces the loop itself
        pace = getattr(self.device, "run_paced", run_paced)
        pace(self.cycle_s, cycle, lambda: self._running, self.tick_lateness_s.append)

    def _step(self) -> None:
        raise NotImplementedError

    def _settle(self, where) -> None:
        """After a cycle that did not end the trajectory: end it (a stop command brought it to rest
        at ``where``) or report it held (a safety stop or a pause did)."""
        settled = self.gate.settle(self._stopped)
        if settled == "aborted":
            self._hold = where
            self._finish("aborted", self.gate.latched)
        elif settled == "held":  # on the path: resumable after reset (safety) or resume (pause)
            self._publish_progress("paused", self.gate.held_reason)
            self._publish_state()  # a mode change is published at once, not at the next state period

    def _finish(self, status: str, reason: str) -> None:
        self._publish_progress(status, reason)
        self._active, self._clock = None, None
        self._publish_state()

    @property
    def _stopped(self) -> bool:
        return self._clock is not None and self._clock.stopped

    def _mode(self) -> str:
        return self.gate.mode(self.device.fault, self._active is not None, self._stopped)

    def _state_reason(self, mode: str) -> str:
        return self.gate.state_reason(mode, self.device.fault)

    def _state(self, mode: str, header: dict):
        """The device's state message; ``header`` holds the fields every device reports."""
        raise NotImplementedError

    def _publish_state(self) -> None:
        self._state_seq += 1
        mode = self._mode()
        skew = self.heartbeat.skew_problem()
        if skew != self._reported_skew:  # in the driver's log once per change, and in every state
            print(f"{self.kind} {self.name!r}: {skew or 'clock skew back within bounds'}", file=sys.stderr, flush=True)
            self._reported_skew = skew
        self._state_pub.put(
            self._state(
                mode,
                dict(
                    seq=self._state_seq,
                    mode=mode,
                    speed_scale=float(self._clock.rate if self._clock is not None else 0.0),
                    trajectory_id=self._active.id if self._active is not None else None,
                    reason=self._state_reason(mode),
                    heartbeat_gap_s=self.heartbeat.take_gap(),
                    clock_offset_s=self.heartbeat.clock_offset_s,
                    encodings=list(self.encodings),
                ),
            )
        )

    def _publish_progress(self, status: str, reason: str = "") -> None:
        traj = self._active
        if traj is None:
            return
        index = traj.samples if status == "succeeded" else min(int(self._clock.s / traj.dt) if self._clock else 0, traj.samples)
        self._progress_seq += 1
        self._progress_pub.put(Progress(seq=self._progress_seq, id=traj.id, index=index, total=traj.samples, status=status, reason=reason))
