"""Shared fixtures: real zenoh sessions on loopback (free ports, no multicast) and real driver
processes started through the CLI, exactly as the runtime starts them."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from hypothesis import settings

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.cell import Cell
from drapecell.core.messages import CobotState, SafetyState, alive_key, decode, device_key, safety_state_key

ROOT = Path(__file__).resolve().parents[1]
# property tests draw the same examples on every run (a CI failure can be reproduced as it was)
settings.register_profile("drapecell", derandomize=True)
settings.load_profile("drapecell")
# The test's own heartbeat is a Python thread in the pytest process, which a loaded machine can
# hold off the CPU for ~0.1 s; drivers started by fixtures allow it this long instead of 0.1 s
# (runs started by the runtime keep the recipe's timeout, and the monitor is real-time).
TEST_SAFETY_TIMEOUT_S = 0.3


@pytest.fixture(autouse=True)
def private_plan_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test plans into its own plan cache (child processes inherit it), so no test reuses a
    plan another test, a benchmark or a person's run left in ~/.cache."""
    cache = tmp_path / "plan-cache"
    monkeypatch.setenv("DRAPECELL_PLAN_CACHE", str(cache))
    return cache


@pytest.fixture(autouse=True)
def private_driver_state(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Every test's drivers keep what survives their restarts (the executed trajectory ids) in
    its own folder (child processes inherit it), not in ~/.local/state."""
    state = tmp_path / "driver-state"
    monkeypatch.setenv("DRAPECELL_STATE_DIR", str(state))
    return state


@pytest.fixture
def bus() -> Iterator[Bus]:
    b = Bus.open(BusSettings.loopback())
    yield b
    b.close()


class Heartbeat:
    """A test-controlled SafetyState publisher: start, change, and go silent at will."""

    def __init__(self, bus: Bus, cell: str = "sim") -> None:
        self._pub = bus.publisher(safety_state_key(cell))
        self._token = bus.token(alive_key(cell, "safety", "monitor"))
        self.speed_scale, self.stop = 1.0, False
        self._silent = threading.Event()
        self._end = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        seq = 0
        while not self._end.is_set():
            if not self._silent.is_set():
                seq += 1
                self._pub.put(
                    SafetyState(
                        seq=seq,
                        speed_scale=self.speed_scale,
                        stop=self.stop,
                        zone="clear",
                        separation_required=0.0,
                        reason="test heartbeat",
                    )
                )
            self._end.wait(0.01)

    def go_silent(self) -> None:
        self._silent.set()

    def resume(self) -> None:
        self._silent.clear()

    def close(self) -> None:
        self._end.set()
        self._thread.join()
        self._token.close()


class StateWatch:
    """Collects a cobot's state stream and waits for conditions on it (no sleeps)."""

    def __init__(self, bus: Bus, cell: str, name: str) -> None:
        self.states: list[CobotState] = []
        self._cond = threading.Condition()
        self._handle = bus.subscribe(device_key(cell, "cobot", name, "state"), self._on)

    def _on(self, _key: str, payload: bytes) -> None:
        state = decode(CobotState, payload)
        with self._cond:
            self.states.append(state)
            self._cond.notify_all()

    def wait(self, predicate: Callable[[CobotState], bool], timeout_s: float = 10.0, what: str = "") -> CobotState:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            start = len(self.states)
            while True:
                for state in self.states[start:]:
                    if predicate(state):
                        return state
                start = len(self.states)
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self.states[-1] if self.states else None
                    raise AssertionError(f"timed out waiting for {what or predicate}; last state: {last}")
                self._cond.wait(left)

    def latest(self) -> CobotState:
        return self.wait(lambda s: True, what="any state")

    def close(self) -> None:
        self._handle.close()


def reset_once_clear(arm, watch: StateWatch, attempts: int = 20) -> None:
    """Reset as the runtime would once the cause is gone; the driver may not have heard the
    clearing heartbeat yet, so a 'cause persists' refusal is retried after more state messages."""
    from drapecell.core.errors import DriverError

    for _ in range(attempts):
        try:
            arm.reset()
            return
        except DriverError as exc:
            if "cause persists" not in str(exc):
                raise
            seq = watch.latest().seq
            watch.wait(lambda s: s.seq >= seq + 2, what="two more states")
    raise AssertionError("reset kept being refused")


def start_process(args: list[str], log: Path) -> subprocess.Popen:
    handle = open(log, "w")
    return subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", *args],
        stdout=handle,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def stop_process(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


def start_sim_arm(bus: Bus, log: Path) -> subprocess.Popen:
    """A real sim cobot driver process on ``bus``'s loopback session, alive on the bus."""
    process = start_process(
        [
            "driver",
            "cobot",
            "--backend",
            "sim",
            "--name",
            "arm",
            "--cell",
            "sim",
            "--safety-timeout",
            str(TEST_SAFETY_TIMEOUT_S),
            "--connect",
            bus.listen_endpoints()[0],
        ],
        log,
    )
    cell = Cell(bus, "sim")
    try:
        cell.wait_alive(
            [alive_key("sim", "cobot", "arm")], 60.0, lambda: "" if process.poll() is None else f"driver exited: {log.read_text()}"
        )
    except BaseException:
        stop_process(process)
        raise
    finally:
        cell.close()
    return process


@pytest.fixture
def sim_arm(bus: Bus, tmp_path: Path):
    """A real sim cobot driver process on the test's loopback session, with a test heartbeat."""
    heartbeat = Heartbeat(bus)
    process = start_sim_arm(bus, tmp_path / "driver.log")
    cell = Cell(bus, "sim")
    watch = StateWatch(bus, "sim", "arm")
    try:
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        yield cell, watch, heartbeat, process
    finally:
        stop_process(process)
        watch.close()
        heartbeat.close()
        cell.close()
