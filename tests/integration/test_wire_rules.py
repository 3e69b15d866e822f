"""The wire's time, replay and size rules against a real sim arm driver process: commands from
too far in the future are refused as stale ones are, a trajectory id runs once, and a
100,000-sample trajectory is accepted and run while the driver keeps receiving its heartbeat on
time (the driver's own view of heartbeat arrival, from its state stream)."""

from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat, StateWatch, start_process, start_sim_arm, stop_process
from drapecell.core.cell import Cell, to_message, trajectory_payload
from drapecell.core.limits import REPLAY_WINDOW_S
from drapecell.core.messages import FRAME_ENCODING, Ack, alive_key, decode, device_key, encode
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot

pytestmark = pytest.mark.integration

ROBOT = load_robot("ur10")
HEARTBEAT_PERIOD_S = 0.01  # the monitor's 100 Hz
JITTER_LIMIT_S = 0.020


def send(cell: Cell, payload: bytes) -> Ack:
    return decode(Ack, cell.bus.request(device_key("sim", "cobot", "arm", "execute"), payload, timeout_s=10.0))


def test_future_commands_are_stale_and_an_id_runs_once(sim_arm):
    cell, watch, _, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = rest_to_rest(start, start + [0.05, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.5), 0.002)
    future = to_message(traj).model_copy(update={"t": time.time() + 3600.0})
    ack = send(cell, encode(future))
    assert not ack.accepted and ack.reason.startswith("stale: sent 3599.") and "s in the future" in ack.reason, ack.reason
    assert watch.latest().mode == "idle"
    payload = trajectory_payload(traj, None, watch.latest().encodings)
    assert isinstance(payload, bytes) and FRAME_ENCODING in watch.latest().encodings
    assert send(cell, payload).accepted
    watch.wait(lambda s: s.mode == "idle" and s.trajectory_id is None and np.allclose(s.q, traj.q[-1], atol=1e-3), what="the move done")
    for again in (payload, encode(to_message(traj))):  # the very bytes, and the same id as JSON
        ack = send(cell, again)
        assert not ack.accepted and ack.reason.startswith(f"replay: trajectory {traj.id} was already executed"), ack.reason
    state = watch.latest()
    assert state.mode == "idle" and np.allclose(state.q, traj.q[-1], atol=1e-3)
    # the clocks here are one clock: the offset the driver estimates is the transport delay
    assert state.clock_offset_s is not None and abs(state.clock_offset_s) < 0.1


@pytest.fixture
def arm_with_monitor(bus, tmp_path):
    """A sim arm driver beside a real safety monitor process (the cell's own 100 Hz heartbeat, at
    its real-time priority), both on the test's session."""
    config = tmp_path / "monitor.json"
    config.write_text(json.dumps({"cell": "sim"}))
    endpoint = bus.listen_endpoints()[0]
    monitor = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.safety.monitor", "--config", str(config), "--connect", endpoint],
        stdout=open(tmp_path / "monitor.log", "w"),
        stderr=subprocess.STDOUT,
    )
    driver = start_process(
        ["driver", "cobot", "--name", "arm", "--cell", "sim", "--connect", endpoint, "--safety-timeout", str(TEST_SAFETY_TIMEOUT_S)],
        tmp_path / "driver.log",
    )
    cell = Cell(bus, "sim")
    watch = StateWatch(bus, "sim", "arm")
    try:
        cell.wait_alive([alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 60.0)
        watch.wait(lambda s: s.mode == "idle" and s.reason == "" and s.heartbeat_gap_s is not None, what="idle, heartbeat")
        yield cell, watch
    finally:
        stop_process(driver)
        stop_process(monitor)
        watch.close()
        cell.close()


def _largest_gap(states, since: float, until: float) -> float:
    gaps = [s.heartbeat_gap_s for s in states if since < s.t <= until and s.heartbeat_gap_s is not None]
    assert gaps, "no heartbeat figures in that window"
    return max(gaps)


def test_a_100k_sample_trajectory_is_accepted_without_holding_up_the_heartbeat(arm_with_monitor):
    """The driver's own view: the largest interval between heartbeat arrivals while it receives,
    decodes and checks a 200 s trajectory at 2 ms is no worse than while it stood idle just before
    (plus 20 ms of jitter); then the trajectory runs. (The machine's own stalls show in both
    windows; bench/bench_large_trajectory.py prints the figures, JSON beside the frame.)"""
    cell, watch = arm_with_monitor
    start = np.asarray(watch.latest().q)
    traj = rest_to_rest(start, start + [0.4, -0.3, 0.3, 0.2, 0.2, -0.3], ROBOT.limits.scaled(0.0037), 0.002)
    assert traj.samples >= 100_000 and traj.duration >= 200.0
    payload = trajectory_payload(traj, None, watch.latest().encodings)
    assert isinstance(payload, bytes) and payload.startswith(b"{")  # a frame, as the driver offers
    idle_from = watch.latest().t
    watch.wait(lambda s: s.t > idle_from + 1.0, what="a second of idle states")
    sent_at = time.time()
    ack = send(cell, payload)
    assert ack.accepted, ack.reason
    acked_at = time.time()
    moving = watch.wait(lambda s: s.trajectory_id == traj.id and s.t > acked_at + 0.5, what="half a second of motion")
    assert moving.mode == "running" and max(abs(v) for v in moving.dq) > 0.0
    baseline = _largest_gap(watch.states, sent_at - 1.0 - (acked_at - sent_at), sent_at)
    during = _largest_gap(watch.states, sent_at, acked_at + 0.5)
    print(
        f"\n{traj.samples} samples ({traj.duration:.0f} s, {len(payload) / 1e6:.1f} MB): accepted in "
        f"{acked_at - sent_at:.3f} s; largest heartbeat gap {during * 1e3:.1f} ms while decoding, "
        f"{baseline * 1e3:.1f} ms idle before"
    )
    assert during - max(baseline, HEARTBEAT_PERIOD_S) < JITTER_LIMIT_S
    assert not any(s.mode in ("stopping", "protective_stop") for s in watch.states if s.t > sent_at)
    cell.cobot("arm").stop("test over")
    rest = watch.wait(lambda s: s.mode == "protective_stop" and s.trajectory_id is None, what="stopped, latched")
    assert max(abs(v) for v in rest.dq) < 1e-3


def test_an_id_executed_before_a_driver_restart_is_refused_after_it(bus, tmp_path):
    """The replay rule survives the driver process: a trajectory it executed — stamped ahead, as a
    host whose clock runs early stamps it, so its time lies after the restart — is refused by the
    restarted driver, as the same bytes and (within its replay window) as the same id stamped
    anew; a new id runs."""
    heartbeat = Heartbeat(bus)
    cell = Cell(bus, "sim")
    watch = StateWatch(bus, "sim", "arm")
    first = start_sim_arm(bus, tmp_path / "driver-1.log")
    second = None
    try:
        start = np.asarray(watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle, heartbeat").q)
        traj = rest_to_rest(start, start + [0.05, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.5), 0.002)
        payload = encode(to_message(traj).model_copy(update={"t": time.time() + 1.5}))
        assert send(cell, payload).accepted
        watch.wait(lambda s: s.mode == "idle" and s.trajectory_id is None and np.allclose(s.q, traj.q[-1], atol=1e-3), what="the move done")
        stop_process(first)
        restarted_at = time.time()
        second = start_sim_arm(bus, tmp_path / "driver-2.log")
        after = watch.wait(lambda s: s.t > restarted_at and s.mode == "idle" and s.reason == "", what="the restarted driver idle")
        assert np.allclose(after.q, start, atol=1e-6)  # the sim arm starts where the trajectory started: it would run
        ack = send(cell, payload)  # the very bytes
        assert not ack.accepted, ack
        if not ack.reason.startswith(f"replay: trajectory {traj.id} was already executed"):  # only once the window is over
            assert ack.reason.startswith("stale") and json.loads(payload)["t"] + 2.0 < time.time() + 0.5, ack.reason
        if time.time() - json.loads(payload)["t"] < REPLAY_WINDOW_S - 0.5:  # still within its replay window
            ack = send(cell, encode(to_message(traj)))  # the same id, stamped now
            assert not ack.accepted and ack.reason.startswith(f"replay: trajectory {traj.id} was already executed"), ack.reason
        fresh = rest_to_rest(start, start + [0.05, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.5), 0.002)
        assert fresh.id != traj.id and send(cell, encode(to_message(fresh))).accepted
        watch.wait(
            lambda s: s.mode == "idle" and s.trajectory_id is None and np.allclose(s.q, fresh.q[-1], atol=1e-3), what="the new move done"
        )
    finally:
        stop_process(first)
        if second is not None:
            stop_process(second)
        watch.close()
        heartbeat.close()
        cell.close()
