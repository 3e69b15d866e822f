"""Fault tests: kill -9 and SIGSTOP of the arm's driver and of the safety monitor mid-motion.

For each: how long until the moving arm is stopping (the monitor's faults) or the run has noticed
(the driver's own faults: its device stops with it), that the run aborts with the reason, and
that the arm did not keep executing its trajectory after the stop began.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from drapecell.core.limits import PERSON_SOURCE_TIMEOUT_S, ZENOH_LEASE_S

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`

RECIPE = (
    (ROOT / "examples" / "recipes" / "demo_move.yaml")
    .read_text()
    .replace(
        "params: {through: [over_mould_left], speed_fraction: 0.6}",
        "params: {through: [over_mould_left, over_mould_right, over_mould_left, over_mould_right], speed_fraction: 0.5}",
    )
)


def start(tmp_path: Path, *options: str) -> subprocess.Popen:
    path = tmp_path / "long.yaml"
    path.write_text(RECIPE)
    return subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(path), "--runs-dir", str(tmp_path / "runs"), *options],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def read_until(process: subprocess.Popen, text: str) -> list[str]:
    lines = []
    for line in process.stdout:
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError("".join(lines))


@pytest.mark.parametrize("target", ["monitor", "driver"])
@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "sigstop"])
def test_fault_mid_motion_stops_the_arm_and_aborts_the_run(tmp_path, target, how):
    process = start(tmp_path)
    lines = read_until(process, "step 0 (move): moving")
    run_dir = Path(next(l for l in lines if "recording to" in l).split("recording to", 1)[1].strip())
    events = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    pid = next(e["pid"] for e in events if e["event"] == ("safety_started" if target == "monitor" else "driver_started"))
    time.sleep(0.5)  # let the arm get up to speed: this is the scenario, not synchronisation
    hit_at = time.time()
    os.kill(pid, how)
    try:
        output, _ = process.communicate(timeout=90)
    finally:
        if how == signal.SIGSTOP:
            os.kill(pid, signal.SIGCONT) if _alive(pid) else None
    assert process.returncode == 1, output
    log = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    finished = log[-1]
    assert finished["event"] == "run_finished" and finished["status"] == "failed"
    assert "vanished" in finished["reason"] or "heartbeat missing" in finished["reason"], finished["reason"]
    noticed_s = next(e["t"] for e in log if e["event"] == "step_finished") - hit_at
    arm = np.load(run_dir / "executed_arm.npz")
    after = arm["t"] > hit_at
    if target == "monitor":
        modes = arm["mode"][after].tolist()
        assert "stopping" in modes or "protective_stop" in modes
        first = int(np.argmax(np.isin(arm["mode"], ["stopping", "protective_stop"]) & after))
        stopping_s = arm["t"][first] - hit_at
        rate = arm["speed_scale"][first:]
        # the trajectory did not go on after the stop began: the rate at which the arm moves along
        # it (the applied speed scale) only ramps down, to zero, and the arm ends at rest
        assert np.all(np.diff(rate) <= 1e-9), "the arm sped up along its trajectory after the stop began"
        assert rate[-1] == 0.0 and np.linalg.norm(arm["dq"][-1]) < 1e-3
        print(f"\n{target} {how.name}: arm stopping {stopping_s * 1000:.0f} ms after the fault, run noticed after {noticed_s:.2f} s")
        assert stopping_s < 0.5
    else:
        # the arm is the driver's own device: with the driver gone its states end; the run noticed
        assert np.all(arm["t"] <= hit_at + 0.05) or how == signal.SIGSTOP
        print(f"\n{target} {how.name}: run noticed after {noticed_s:.2f} s")
    assert noticed_s < 5.0


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except OSError:
        return False


# how soon the arm must be stopping: a killed device's token goes at once; a suspended one's
# lease expires (ZENOH_LEASE_S) — a camera's detector falls silent sooner (PERSON_SOURCE_TIMEOUT_S)
STOPPING_WITHIN_S = {
    (signal.SIGKILL, "grid"): 0.5,
    (signal.SIGKILL, "camera"): 0.5,
    (signal.SIGSTOP, "grid"): ZENOH_LEASE_S + 1.0,
    (signal.SIGSTOP, "camera"): PERSON_SOURCE_TIMEOUT_S + 0.5,
}


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "sigstop"])
@pytest.mark.parametrize("recipe_name,kind", [("edge_panel_0_90.yaml", "grid"), ("demo_camera_person.yaml", "camera")])
def test_kill_9_of_another_device_stops_the_moving_arm_and_the_run(tmp_path, recipe_name, kind, how):
    """The grid tool or the person-detecting camera dies (or hangs) while the arm moves: the arm is
    stopping within a fraction of a second of a kill (the runtime stops it; for the camera the
    monitor does too), within the liveliness lease of a hang (for the camera: within the person
    detection timeout, the monitor stops it)."""
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "drapecell.core.cli",
            "run",
            str(ROOT / "examples" / "recipes" / recipe_name),
            "--runs-dir",
            str(tmp_path / "runs"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines = read_until(process, "): moving")
    run_dir = Path(next(l for l in lines if "recording to" in l).split("recording to", 1)[1].strip())
    events = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()]
    pid = next(e["pid"] for e in events if e["event"] == "driver_started" and e["kind"] == kind)
    time.sleep(0.3)  # into the motion: the scenario, not synchronisation
    hit_at = time.time()
    os.kill(pid, how)
    try:
        output, _ = process.communicate(timeout=90)  # the runtime ends the suspended driver (SIGKILL after its grace)
    finally:
        if how == signal.SIGSTOP and _alive(pid):
            os.kill(pid, signal.SIGCONT)
    assert process.returncode == 1, output
    finished = [json.loads(l) for l in (run_dir / "events.jsonl").read_text().splitlines()][-1]
    assert finished["status"] == "failed", finished
    assert "vanished" in finished["reason"] or (how == signal.SIGSTOP and "silent" in finished["reason"]), finished
    arm = np.load(run_dir / "executed_arm.npz")
    after = arm["t"] > hit_at
    stop = np.isin(arm["mode"], ["stopping", "protective_stop"]) & after
    assert stop.any(), "the arm was not stopped"
    first = int(np.argmax(stop))
    print(f"\n{kind} {how.name}: arm stopping {(arm['t'][first] - hit_at) * 1000:.0f} ms after the fault ({finished['reason']})")
    assert arm["t"][first] - hit_at < STOPPING_WITHIN_S[how, kind]
    assert np.all(np.diff(arm["speed_scale"][first:]) <= 1e-9) and arm["speed_scale"][-1] == 0.0


# --- the runtime itself -----------------------------------------------------------------------


def _gone(pid: int) -> bool:
    """Exited (a zombie waiting for a reaper counts as gone: it runs nothing)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _started_pids(run_dir: Path) -> dict[int, str]:
    """Every process the runtime started for this run, by pid."""
    pids = {}
    for line in (run_dir / "events.jsonl").read_text().splitlines():
        event = json.loads(line)
        if event["event"].endswith("_started") and "pid" in event:
            pids[event["pid"]] = event["event"] + (f" {event['kind']}" if "kind" in event else "")
    return pids


class StateTap:
    """The arm's state stream as an outside observer on the cell's session sees it."""

    def __init__(self, endpoint: str) -> None:
        import threading

        from drapecell.core.bus import Bus, BusSettings
        from drapecell.core.messages import CobotState, decode, device_key

        self.states: list = []
        self._changed = threading.Condition()
        self._decode = lambda payload: decode(CobotState, payload)
        self.bus = Bus.open(BusSettings.loopback(connect=[endpoint]))
        self._sub = self.bus.subscribe(device_key("sim", "cobot", "arm", "state"), self._on_state)

    def _on_state(self, _key: str, payload: bytes) -> None:
        state = self._decode(payload)
        with self._changed:
            self.states.append(state)
            self._changed.notify_all()

    def wait(self, predicate, timeout_s: float, what: str):
        with self._changed:
            if not self._changed.wait_for(lambda: any(predicate(s) for s in self.states), timeout_s):
                raise AssertionError(f"no arm state {what} within {timeout_s} s")
            return next(s for s in self.states if predicate(s))

    def close(self) -> None:
        self._sub.close()
        self.bus.close()


def _endpoint_of(pid: int) -> str:
    args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    return args[args.index(b"--connect") + 1].decode()


def _wait_all_gone(pids, timeout_s: float) -> list[int]:
    import threading

    deadline = time.monotonic() + timeout_s
    left = [p for p in pids if not _gone(p)]
    while left and time.monotonic() < deadline:
        threading.Event().wait(0.02)  # polling a condition (the kernel has no wait for a non-child)
        left = [p for p in left if not _gone(p)]
    return left


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGSTOP], ids=["kill-9", "sigstop"])
def test_the_runtime_dying_mid_motion_stops_the_arm_and_leaves_no_process(tmp_path, how):
    """kill -9 of ``drapecell run`` while the arm moves: every process it started ends with it
    (the arm's driver stops the arm first), the arm is stopping within the heartbeat timeout plus
    a cycle. SIGSTOP (a hung runtime): its liveliness lease expires, the monitor stops the cell
    and every process it started (the arm's driver stopping the arm first) ends within 2 s.
    A live view beside the run is one of them, and it closes its recording before it goes."""
    live = tmp_path / "live.rrd"
    process = start(tmp_path, "--view", "--view-to", str(live))
    lines = read_until(process, "step 0 (move): moving")
    run_dir = Path(next(l for l in lines if "recording to" in l).split("recording to", 1)[1].strip())
    pids = _started_pids(run_dir)
    assert "viewer_started" in pids.values(), pids
    driver = next(p for p, what in pids.items() if what == "driver_started cobot")
    tap = StateTap(_endpoint_of(driver))
    try:
        tap.wait(lambda s: s.mode == "running" and max(abs(v) for v in s.dq) > 0.05, 10.0, "moving")
        hit_at = time.time()
        os.kill(process.pid, how)
        stopping = tap.wait(lambda s: s.t > hit_at and s.mode in ("stopping", "protective_stop", "idle"), 5.0, "stopping after the fault")
        stopping_s = stopping.t - hit_at
        if how == signal.SIGKILL:
            left = _wait_all_gone(list(pids), max(0.0, hit_at + 2.0 - time.time()))
            print(
                f"\nruntime kill -9: arm {stopping.mode} {stopping_s * 1000:.0f} ms after ({stopping.reason}); "
                f"{len(pids)} started processes, {len(left)} left 2 s after"
                + ("" if left else f" (the last gone by {time.time() - hit_at:.2f} s)")
            )
            assert not left, {p: pids[p] for p in left}
            assert stopping_s <= 0.6
        else:
            assert "runtime vanished" in stopping.reason or "shutting down" in stopping.reason, stopping.reason
            assert stopping_s <= 3.0  # the liveliness lease (about 1 s) plus the stop
            # the arm came to rest: nothing runs the trajectory on
            rest = tap.wait(lambda s: s.t > stopping.t and s.mode in ("protective_stop", "idle"), 3.0, "at rest")
            assert max(abs(v) for v in rest.dq) < 1e-3
            # and nothing of the run is left: each process ends once the runtime's token is gone
            left = _wait_all_gone(list(pids), max(0.0, stopping.t + 2.0 - time.time()))
            late = _wait_all_gone(left, 10.0)  # for the figure: when the last one went, if late
            print(
                f"\nruntime SIGSTOP: arm {stopping.mode} {stopping_s * 1000:.0f} ms after ({stopping.reason}); "
                f"{len(pids)} started processes, {len(left)} left 2 s after the stop began, "
                f"the last gone {time.time() - hit_at:.2f} s after the SIGSTOP{' (some never)' if late else ''}"
            )
            assert not left, {p: pids[p] for p in left}
        from rerun.chunk import RrdReader

        drawn = {chunk.entity_path for chunk in RrdReader(live).stream()}  # complete: rerun's reader reads it to the end
        assert "/world/arm/shoulder_link_0" in drawn, sorted(drawn)
    finally:
        if how == signal.SIGSTOP:
            os.kill(process.pid, signal.SIGCONT)
        tap.close()
        if process.poll() is None:
            process.kill()
        process.communicate(timeout=30)
        for pid in pids:
            if not _gone(pid):
                os.kill(pid, signal.SIGKILL)
