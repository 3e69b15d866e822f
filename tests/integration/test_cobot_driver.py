"""The sim cobot driver as a real process on real zenoh sessions: it executes what is valid,
rejects what is not (and does not move), and stops safely when the heartbeat goes."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from conftest import reset_once_clear
from drapecell.core.cell import to_message
from drapecell.core.messages import Ack, Command, decode, device_key, encode
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot
from drapecell.core.skill import Control, Status

pytestmark = pytest.mark.integration

ROBOT = load_robot("ur10")
HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])


def move_from(q_start, delta, fraction=0.5):
    return rest_to_rest(q_start, np.asarray(q_start) + np.asarray(delta), ROBOT.limits.scaled(fraction), 0.002)


def send(cell, payload: bytes) -> Ack:
    return decode(Ack, cell.bus.request(device_key("sim", "cobot", "arm", "execute"), payload))


def test_trajectory_executes_and_the_state_stream_shows_it(sim_arm):
    cell, watch, _, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [0.3, -0.2, 0.25, 0.0, 0.1, -0.3])
    outcome = cell.cobot("arm").execute(traj, Control())
    assert outcome.status is Status.SUCCEEDED, outcome.reason
    final = watch.wait(lambda s: s.mode == "idle", what="idle after the move")
    assert np.allclose(final.q, traj.q[-1], atol=1e-3)
    moving = [s for s in watch.states if s.trajectory_id == traj.id]
    assert moving and max(np.max(np.abs(s.dq)) for s in moving) > 0.1
    # the TCP pose on the wire is forward kinematics of the reported joints
    assert np.allclose(final.tcp[:3], ROBOT.fk(np.asarray(final.q))[:3, 3], atol=1e-6)
    # the state stream runs at >= 100 Hz
    seqs = [s.seq for s in watch.states]
    assert seqs == sorted(seqs)
    span = watch.states[-1].t - watch.states[0].t
    assert (len(watch.states) - 1) / span >= 100.0


def _bad_messages(start: np.ndarray) -> dict[str, tuple[bytes, str]]:
    good = to_message(move_from(start, [0.2, 0.0, 0.0, 0.0, 0.0, 0.0]))
    raw = json.loads(encode(good))

    def variant(**changes) -> bytes:
        return json.dumps({**raw, **changes}).encode()

    q_nan = [row[:] for row in raw["q"]]
    q_nan[5][2] = float("nan")
    q_jump = [row[:] for row in raw["q"]]
    for row in q_jump[100:]:
        row[1] += 0.3
    far = to_message(move_from(start + np.array([0.5, 0, 0, 0, 0, 0]), [0.1, 0, 0, 0, 0, 0]))
    too_fast = rest_to_rest(start, start + [1.0, 0, 0, 0, 0, 0], ROBOT.limits, 0.002)
    fast = json.loads(encode(to_message(too_fast)))
    fast["max_dq"] = [v * 3 for v in fast["max_dq"]]
    outside = [row[:] for row in raw["q"]]
    outside[-1][2] = 4.0
    return {
        "malformed": (b"{not json", "not JSON"),
        "missing field": (json.dumps({k: v for k, v in raw.items() if k != "dq"}).encode(), "JointTrajectory.dq"),
        "nan": (variant(q=q_nan), "not finite"),
        "wrong version": (variant(v=2), "unsupported message version 2"),
        "stale": (variant(t=time.time() - 60.0), "stale"),
        "wrong joints": (variant(joint_names=["a", "b", "c", "d", "e", "f"]), "joint_names"),
        "discontinuous inside": (variant(q=q_jump), "position continuity"),
        "discontinuous with arm": (encode(far), "discontinuous with the arm"),
        "stated limits too high": (json.dumps(fast).encode(), "exceeds this arm's"),
        "joint limit": (variant(q=outside), "joint position"),
        "ragged": (variant(q=raw["q"][:-1]), "differ in shape"),
    }


def test_bad_trajectories_are_rejected_with_reasons_and_the_arm_does_not_move(sim_arm):
    cell, watch, _, _ = sim_arm
    before = watch.latest()
    for label, (payload, expected) in _bad_messages(np.asarray(before.q)).items():
        ack = send(cell, payload)
        assert not ack.accepted, label
        assert expected in ack.reason, f"{label}: {ack.reason}"
    after = watch.wait(lambda s: s.seq > before.seq + 10, what="more states")
    assert after.mode == "idle"
    assert np.allclose(after.q, before.q, atol=1e-9)
    assert all(s.trajectory_id is None for s in watch.states)


def test_missing_heartbeat_stops_a_moving_arm_smoothly_and_latches(sim_arm):
    cell, watch, heartbeat, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [1.2, 0.0, 0.0, 0.0, 0.0, 0.0], fraction=0.8)
    assert send(cell, encode(to_message(traj))).accepted
    watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.5, what="moving fast")
    heartbeat.go_silent()
    stopping = watch.wait(lambda s: s.mode == "stopping", timeout_s=2.0, what="stopping")
    assert "heartbeat missing" in stopping.reason
    stopped = watch.wait(lambda s: s.mode == "protective_stop", timeout_s=5.0, what="latched")
    assert np.allclose(stopped.dq, 0.0, atol=1e-3)  # the servo settles the last fraction of a mrad/s
    assert abs(stopped.q[0] - traj.q[-1][0]) > 0.05, "the arm stopped before its goal"
    # jerk-limited ramp: velocity changes at most by the stop's acceleration budget per state period
    during = [s for s in watch.states if s.seq >= stopping.seq - 1 and s.seq <= stopped.seq]
    dq0 = np.array([s.dq[0] for s in during])
    periods = np.diff([s.seq for s in during])  # a state message lost under load spans two periods
    assert np.max(np.abs(np.diff(dq0)) / periods) < ROBOT.limits.max_acceleration[0] * 2.0 * 0.008 + 1e-6
    # the stop latches: a reset is refused while the heartbeat is still missing …
    ack = cell.bus.command(device_key("sim", "cobot", "arm", "reset"), Command())
    assert not ack.accepted and "cause persists" in ack.reason
    # … and a new trajectory is refused while latched
    again = send(cell, encode(to_message(move_from(np.asarray(stopped.q), [0.1, 0, 0, 0, 0, 0]))))
    assert not again.accepted and "reset first" in again.reason
    heartbeat.resume()
    watch.wait(lambda s: s.seq > stopped.seq + 5, what="states after the heartbeat is back")
    assert watch.latest().mode == "protective_stop", "the latch does not clear by itself"
    assert watch.latest().trajectory_id == traj.id, "a safety stop holds the trajectory"
    reset_once_clear(cell.cobot("arm"), watch)
    held = watch.wait(lambda s: s.mode == "paused", what="held after reset, waiting for resume")
    assert np.allclose(held.q, stopped.q, atol=1e-4)
    assert cell.bus.command(device_key("sim", "cobot", "arm", "resume"), Command()).accepted
    done = watch.wait(lambda s: s.mode == "idle", timeout_s=15.0, what="the held trajectory finished")
    assert np.allclose(done.q, traj.q[-1], atol=1e-3), "resumed from the stop point to the goal"


def test_speed_scale_slows_the_arm_smoothly(sim_arm):
    cell, watch, heartbeat, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], fraction=0.5)
    assert send(cell, encode(to_message(traj))).accepted
    watch.wait(lambda s: s.mode == "running" and s.speed_scale > 0.99, what="full speed")
    heartbeat.speed_scale = 0.3
    slowed = watch.wait(lambda s: abs(s.speed_scale - 0.3) < 1e-3, timeout_s=5.0, what="scaled to 0.3")
    assert slowed.mode == "running"
    ramp = [s.speed_scale for s in watch.states if s.trajectory_id == traj.id]
    assert np.max(np.abs(np.diff(ramp))) < 0.1, "the scale ramps, it does not jump"
    heartbeat.speed_scale = 1.0
    done = watch.wait(lambda s: s.mode == "idle", timeout_s=15.0, what="done")
    assert np.allclose(done.q, traj.q[-1], atol=1e-3)


def test_safety_stop_and_stop_command_latch(sim_arm):
    cell, watch, heartbeat, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [0.8, 0.0, 0.0, 0.0, 0.0, 0.0])
    arm = cell.cobot("arm")
    assert send(cell, encode(to_message(traj))).accepted
    watch.wait(lambda s: s.mode == "running", what="running")
    arm.stop("test stop")
    latched = watch.wait(lambda s: s.mode == "protective_stop", timeout_s=5.0, what="latched")
    assert "stop requested: test stop" in latched.reason
    arm.reset()
    idle = watch.wait(lambda s: s.mode == "idle", what="idle")
    heartbeat.stop = True
    watch.wait(lambda s: s.mode == "protective_stop" and "safety stop" in s.reason, what="safety stop latched")
    heartbeat.stop = False
    reset_once_clear(arm, watch)
    watch.wait(lambda s: s.mode == "idle", what="idle again")
    assert idle is not None


def test_pause_holds_on_the_path_and_resume_finishes(sim_arm):
    cell, watch, _, _ = sim_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [0.8, 0.0, 0.0, 0.0, 0.0, 0.0])
    control = Control()
    import threading

    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("outcome", cell.cobot("arm").execute(traj, control)))
    runner.start()
    watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.2, what="moving")
    control.pause()
    paused = watch.wait(lambda s: s.mode == "paused", timeout_s=5.0, what="paused")
    assert np.allclose(paused.dq, 0.0, atol=1e-4)
    # on the path: the paused joints are a point of the planned trajectory
    distance = np.min(np.linalg.norm(traj.q - np.asarray(paused.q), axis=1))
    assert distance < 2e-3
    control.resume()
    runner.join(timeout=20)
    assert result["outcome"].status is Status.SUCCEEDED
    assert np.allclose(watch.wait(lambda s: s.mode == "idle").q, traj.q[-1], atol=1e-3)
