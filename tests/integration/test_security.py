"""The documented secure cell (examples/cells/secure): a router with user/password sign-in and
an access-control list. Real router, driver and monitor processes; the test is the runtime and
an intruder. Only the runtime's commands move the arm; only the monitor's heartbeat counts."""

from __future__ import annotations


import subprocess
import sys
import threading

import numpy as np
import pytest

from conftest import ROOT, StateWatch, start_process, stop_process
from drapecell.core.bus import Bus, BusSettings, free_port
from drapecell.core.cell import Cell, to_message
from drapecell.core.errors import BusError
from drapecell.core.messages import Command, SafetyState, alive_key, device_key, safety_state_key
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot
from drapecell.core.skill import Control, Status

pytestmark = pytest.mark.integration

SECURE = ROOT / "examples" / "cells" / "secure"
ROBOT = load_robot("ur10")


@pytest.fixture
def secure_cell(tmp_path):
    port = free_port()
    for f in SECURE.iterdir():
        text = f.read_text().replace("127.0.0.1:7450", f"127.0.0.1:{port}")
        (tmp_path / f.name).write_text(text)
    (tmp_path / "monitor_config.json").write_text('{"cell": "sim"}')
    router = start_process(["router", "--zenoh", str(tmp_path / "router.json5")], tmp_path / "router.log")
    processes = [router]
    runtime = None
    try:
        runtime = _open_when_up(tmp_path / "runtime.json5", router, tmp_path / "router.log")
        processes.append(start_process(["driver", "cobot", "--name", "arm", "--zenoh", str(tmp_path / "arm.json5")], tmp_path / "arm.log"))
        processes.append(
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "drapecell.core.safety.monitor",
                    "--config",
                    str(tmp_path / "monitor_config.json"),
                    "--zenoh",
                    str(tmp_path / "monitor.json5"),
                ]
            )
        )
        cell = Cell(runtime, "sim")
        cell.wait_alive([alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 30.0)
        watch = StateWatch(runtime, "sim", "arm")
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with the monitor's heartbeat")
        intruder = Bus.open(BusSettings(config_file=tmp_path / "viewer.json5"))
        yield tmp_path, runtime, intruder, cell, watch, processes
        intruder.close()
        watch.close()
        cell.close()
    finally:
        for process in reversed(processes):
            stop_process(process)
        if runtime is not None:
            runtime.close()


def _open_when_up(config, router, log) -> Bus:
    """The router takes a moment to listen; a client's open fails at once until then."""
    done = threading.Event()
    for _ in range(100):
        try:
            return Bus.open(BusSettings(config_file=config))
        except BusError:
            if router.poll() is not None:
                raise AssertionError(log.read_text())
            done.wait(0.1)
    raise AssertionError("the router did not come up")


def test_only_the_runtime_commands_the_arm(secure_cell):
    _, runtime, intruder, cell, watch, _ = secure_cell
    start = np.asarray(watch.latest().q)
    traj = rest_to_rest(start, start + [0.4, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.5), 0.002)
    execute = device_key("sim", "cobot", "arm", "execute")
    with pytest.raises(BusError, match="no reply"):
        intruder.command(execute, to_message(traj), timeout_s=1.0)
    with pytest.raises(BusError, match="no reply"):
        intruder.command(device_key("sim", "cobot", "arm", "reset"), Command(), timeout_s=1.0)
    seq = watch.latest().seq
    watch.wait(lambda s: s.seq > seq + 20, what="states after the intruder's attempt")
    assert all(s.trajectory_id is None for s in watch.states), "the intruder's trajectory ran"
    # the intruder may read state (it is signed in): its own subscription sees the arm
    seen = StateWatch(intruder, "sim", "arm")
    seen.latest()
    seen.close()
    # the runtime's command is accepted and runs
    assert cell.cobot("arm").execute(traj, Control()).status is Status.SUCCEEDED


def test_fake_heartbeats_have_no_effect(secure_cell):
    tmp_path, runtime, intruder, cell, watch, processes = secure_cell
    start = np.asarray(watch.latest().q)
    traj = rest_to_rest(start, start + [0.8, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.4), 0.002)
    assert runtime.command(device_key("sim", "cobot", "arm", "execute"), to_message(traj)).accepted
    watch.wait(lambda s: s.mode == "running", what="running")
    fake = intruder.publisher(safety_state_key("sim"))
    for seq in range(30):  # a forged stop must not stop the arm
        fake.put(SafetyState(seq=10_000 + seq, speed_scale=0.0, stop=True, zone="protective", separation_required=9.9, reason="forged"))
    done = watch.wait(lambda s: s.mode in ("idle", "protective_stop", "stopping"), timeout_s=15, what="the move's end")
    assert done.mode == "idle" and np.allclose(done.q, traj.q[-1], atol=1e-3)
    # and a forged "all clear" does not keep a driver going once the real monitor is gone
    monitor = processes[-1]
    stop_process(monitor)
    stopping = threading.Event()

    def forge() -> None:
        seq = 0
        while not stopping.is_set():
            seq += 1
            fake.put(SafetyState(seq=seq, speed_scale=1.0, stop=False, zone="clear", separation_required=0.0, reason="forged"))
            stopping.wait(0.01)

    forger = threading.Thread(target=forge)
    forger.start()
    try:
        latched = watch.wait(lambda s: s.mode == "protective_stop", timeout_s=5, what="latched without the monitor")
        assert "heartbeat missing" in latched.reason
    finally:
        stopping.set()
        forger.join()


def test_a_wrong_password_is_refused_at_once(tmp_path, secure_cell):
    config_dir = secure_cell[0]
    bad = config_dir / "bad.json5"
    bad.write_text((config_dir / "viewer.json5").read_text().replace("change-me-viewer", "guess"))
    with pytest.raises(BusError, match="cannot open zenoh session"):
        Bus.open(BusSettings(config_file=bad))


@pytest.mark.slow
def test_a_whole_run_through_the_secure_router(secure_cell):
    """The README's secure-cell commands: the runtime and its monitor sign in with their own
    identities (the fixture's monitor is stopped first so only the run's monitor beats)."""
    tmp_path, _, _, _, watch, processes = secure_cell
    stop_process(processes[-1])
    recipe = ROOT / "examples" / "recipes" / "demo_move.yaml"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "drapecell.core.cli",
            "run",
            str(recipe),
            "--zenoh",
            str(tmp_path / "runtime.json5"),
            "--monitor-zenoh",
            str(tmp_path / "monitor.json5"),
            "--runs-dir",
            str(tmp_path / "runs"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "run succeeded" in result.stdout
