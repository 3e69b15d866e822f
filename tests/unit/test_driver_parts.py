"""The cobot driver's pieces without processes: path clock, sim arm physics, acceptance checks."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.cell import to_message
from drapecell.core.messages import ToolAction
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot
from drapecell.drivers.cobot import acceptance
from drapecell.drivers.cobot.sim import HOME, SimArm
from drapecell.core.limits import STOP_TIME_S
from drapecell.core.motion.time_scaling import MIN_STOP_ACCELERATION, ClockLimits, PathClock, clock_limits, sample_at

ROBOT = load_robot("ur10")


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.floats(0.05, 1.0), st.floats(0.0, 1.0), st.floats(0.5, 20.0), st.floats(5.0, 400.0))
def test_path_clock_reaches_its_target_rate_within_its_limits(start, target, max_acc, max_jerk):
    clock = PathClock(0.002, ClockLimits(max_acc, max_jerk), rate=start)
    rates, accs = [clock.rate], [clock.rate_dot]
    for _ in range(20000):
        clock.tick(target)
        rates.append(clock.rate)
        accs.append(clock.rate_dot)
        if abs(clock.rate - target) < 1e-9 and abs(clock.rate_dot) < 1e-9:
            break
    assert abs(clock.rate - target) < 1e-6
    assert max(abs(a) for a in accs) <= max_acc * (1 + 1e-6)
    jerk = np.diff(accs) / 0.002
    assert np.max(np.abs(jerk)) <= max_jerk * (1 + 1e-6) + 1e-6
    assert min(rates) >= 0.0


def test_clock_limits_use_half_of_each_joint_budget_but_stop_within_the_stop_time():
    slow = clock_limits(np.array([0.2, 0.1]), np.array([4.0, 4.0]), np.array([40.0, 40.0]))
    assert slow.max_acceleration == pytest.approx(10.0)  # 0.5 · 4 / 0.2
    assert slow.max_jerk == pytest.approx(100.0)
    fast = clock_limits(np.array([2.0, 0.5]), np.array([4.0, 4.0]), np.array([40.0, 40.0]))
    assert fast.max_acceleration == pytest.approx(MIN_STOP_ACCELERATION)  # the budget alone (1.0) stops too slowly
    clock = PathClock(0.002, fast, rate=1.0)
    ticks = 0
    while not clock.stopped:
        clock.tick(0.0)
        ticks += 1
    assert ticks * 0.002 <= STOP_TIME_S


def test_sample_at_hits_samples_exactly_and_interpolates_between():
    traj = rest_to_rest(HOME, HOME + 0.3, ROBOT.limits.scaled(0.5), 0.002)
    q, dq, ddq = sample_at(traj.dt, traj.q, traj.dq, traj.ddq, 37 * traj.dt)
    assert np.allclose(q, traj.q[37]) and np.allclose(dq, traj.dq[37]) and np.allclose(ddq, traj.ddq[37])
    q_mid, _, _ = sample_at(traj.dt, traj.q, traj.dq, traj.ddq, 37.5 * traj.dt)
    assert np.all((q_mid - traj.q[37]) * (traj.q[38] - q_mid) >= -1e-12)


def test_sim_arm_follows_a_valid_reference_closely():
    traj = rest_to_rest(HOME, HOME + np.array([0.5, -0.3, 0.4, 0.2, -0.2, 0.6]), ROBOT.limits.scaled(0.8), 0.002)
    arm = SimArm(ROBOT, HOME, 0.002)
    worst = 0.0
    for q, dq, ddq in zip(traj.q, traj.dq, traj.ddq):
        arm.servo(q, dq, ddq)
        worst = max(worst, float(np.max(np.abs(arm.q - q))))
    assert not arm.fault
    assert worst < 1e-4


def test_sim_arm_faults_instead_of_teleporting():
    arm = SimArm(ROBOT, HOME, 0.002)
    target = HOME.copy()
    target[1] += 0.2
    arm.servo(target, np.zeros(6), np.zeros(6))
    assert "following error" in arm.fault
    assert np.allclose(arm.q, HOME)
    arm.clear_fault()
    near_limit = HOME.copy()
    near_limit[2] = ROBOT.limits.upper[2] - 1e-4
    arm = SimArm(ROBOT, near_limit, 0.002)
    for _ in range(200):
        push = arm.q.copy()
        push[2] += 0.01
        arm.servo(push, np.full(6, 0.0), np.zeros(6))
        if arm.fault:
            break
    assert "elbow_joint reached its position limit" in arm.fault
    assert arm.q[2] <= ROBOT.limits.upper[2]


def test_acceptance_of_a_good_trajectory_and_reasons_for_bad_ones():
    traj = rest_to_rest(HOME, HOME + 0.2, ROBOT.limits.scaled(0.5), 0.002)
    message = to_message(traj)
    reason, accepted = acceptance.check(message, ROBOT.limits, HOME, np.zeros(6))
    assert reason == "" and accepted.samples == traj.samples
    moving = acceptance.check(message, ROBOT.limits, HOME, np.full(6, 0.1))[0]
    assert "dq[0]" in moving
    not_at_rest = message.model_copy(update={"dq": message.dq[:-1] + [[0.2] * 6]})
    assert "continuity" in acceptance.check(not_at_rest, ROBOT.limits, HOME, np.zeros(6))[0]
    old = message.model_copy(update={"t": time.time() - 10})
    assert acceptance.check(old, ROBOT.limits, HOME, np.zeros(6))[0].startswith("stale")
    with_action = message.model_copy(update={"actions": [ToolAction(at=3, tool="gripper", command="close")]})
    assert "no tool 'gripper'" in acceptance.check(with_action, ROBOT.limits, HOME, np.zeros(6))[0]
    bad_dt = message.model_copy(update={"dt": 0.0})
    assert "dt must be a positive" in acceptance.check(bad_dt, ROBOT.limits, HOME, np.zeros(6))[0]


def test_start_at_is_accepted_within_its_window_only():
    traj = rest_to_rest(HOME, HOME + 0.2, ROBOT.limits.scaled(0.5), 0.002)
    now = time.time()
    ok = to_message(traj, start_at=now + 1.0)
    assert acceptance.check(ok, ROBOT.limits, HOME, np.zeros(6), now=now)[0] == ""
    far = to_message(traj, start_at=now + 60.0)
    assert "start_at is 60.00 s from now" in acceptance.check(far, ROBOT.limits, HOME, np.zeros(6), now=now)[0]


def test_heartbeat_watch_measures_gaps_and_reports_clock_skew():
    from drapecell.core.messages import SafetyState
    from drapecell.drivers.protocol_parts import CLOCK_SKEW_REPORT_S, HeartbeatWatch

    watch = HeartbeatWatch(0.1)
    sent = 1_000_000.0
    for k, (arrived, delay) in enumerate([(0.0, 0.002), (0.010, 0.001), (0.035, 0.003), (0.045, 0.002)]):
        state = SafetyState(t=sent + arrived, seq=k, speed_scale=1.0, stop=False, zone="clear", separation_required=0.0)
        watch.take(state, 50.0 + arrived, sent + arrived + delay)
    assert watch.take_gap() == pytest.approx(0.025) and watch.take_gap() is None
    assert watch.clock_offset_s == pytest.approx(0.001) and watch.skew_problem() == ""
    late = SafetyState(t=sent, seq=9, speed_scale=1.0, stop=False, zone="clear", separation_required=0.0)
    skewed = HeartbeatWatch(0.1)
    skewed.take(late, 60.0, sent - 0.8)  # this host's clock runs 0.8 s behind the monitor's
    assert skewed.clock_offset_s == pytest.approx(-0.8)
    assert "clock skew" in skewed.skew_problem() and f"{CLOCK_SKEW_REPORT_S:.2f} s" in skewed.skew_problem()


@pytest.mark.parametrize(
    "offset_s,expected", [(3600.0, "in the future"), (-3600.0, "ago"), (1.5, ""), (-1.5, ""), (float("nan"), "not a number")]
)
def test_command_times_are_bounded_both_ways(offset_s, expected):
    from drapecell.drivers.protocol_parts import command_time_problem

    now = 1_000_000.0
    problem = command_time_problem(now + offset_s, now)
    assert (expected in problem and problem.startswith("stale")) if expected else problem == ""


def test_executed_ids_are_single_use_and_bounded():
    from drapecell.drivers.protocol_parts import ExecutedIds

    ids = ExecutedIds(limit=3)
    for name in "abcd":
        ids.add(name)
    assert "a" not in ids and all(n in ids for n in "bcd")


@given(stamped=st.floats(1e9, 2e9), later=st.floats(-100.0, 100.0))
def test_an_executed_id_is_refused_within_the_replay_window_of_its_command_and_runs_again_later(stamped, later):
    """The same command replayed, or the id re-stamped close to it, is refused; the same id sent
    well after (a cached plan run again on a long-running cell) is a new command."""
    from drapecell.core.limits import REPLAY_WINDOW_S
    from drapecell.drivers.protocol_parts import ExecutedIds

    ids = ExecutedIds()
    ids.add("plan-step-0", stamped)
    sent = stamped + later
    refused = ids.refusal("plan-step-0", sent)
    assert bool(refused) == (abs(sent - stamped) <= REPLAY_WINDOW_S), (later, refused)
    assert ids.refusal("another", stamped + later) == ""


def test_executed_ids_outlive_the_process_and_a_damaged_file_refuses_what_came_before(tmp_path):
    from drapecell.core.limits import COMMAND_STALE_S
    from drapecell.drivers.protocol_parts import PERSISTED_IDS, ExecutedIds

    path = tmp_path / "sim" / "cobot-arm.executed.json"
    first = ExecutedIds(path=path, started=1000.0)
    for k in range(PERSISTED_IDS + 5):
        first.add(f"t{k}", 1000.0 + k)
    again = ExecutedIds(path=path, started=3000.0)  # the next process
    newest, stamped = f"t{PERSISTED_IDS + 4}", 1000.0 + PERSISTED_IDS + 4
    assert again.refusal(newest, stamped).startswith("replay: trajectory")  # the same command replayed
    assert "t4" not in again and "t5" in again  # the newest PERSISTED_IDS by command time
    assert again.refusal("new", 3000.0) == "" and not again.problem
    for damage in ("{nope", "[1, 2]", '{"executed": {"x": "soon"}}', '{"other": 1}'):
        path.write_text(damage)
        damaged = ExecutedIds(path=path, started=5000.0)
        assert damaged.problem and str(path) in damaged.problem, damage
        assert damaged.refusal("new", 5000.0 + COMMAND_STALE_S - 0.01).startswith("replay: sent before"), damage
        assert damaged.refusal("new", 5000.0 + COMMAND_STALE_S) == ""
    assert ExecutedIds(path=tmp_path / "none.json", started=1.0).refusal("x", 0.5) == ""  # no file yet: nothing executed


def test_an_id_that_cannot_be_recorded_does_not_count_as_executed(tmp_path):
    from drapecell.drivers.protocol_parts import ExecutedIds

    blocker = tmp_path / "a-file"
    blocker.write_text("")
    ids = ExecutedIds(path=blocker / "sim" / "ids.json")  # its folder cannot be made
    with pytest.raises(OSError):
        ids.add("x", 1.0)
    assert "x" not in ids


def test_a_binary_frame_decodes_to_the_same_trajectory_and_bad_frames_are_refused():
    from drapecell.core.cell import trajectory_payload
    from drapecell.core.errors import MessageError
    from drapecell.core.messages import decode_joint_trajectory, encode

    traj = rest_to_rest(HOME, HOME + [0.2, 0, 0, 0, 0, 0], ROBOT.limits.scaled(0.5), 0.002)
    frame = trajectory_payload(traj, None, ["json", "f64le"])
    message = decode_joint_trajectory(frame)
    assert message.id == traj.id and np.array_equal(message.q, traj.q) and np.array_equal(message.ddq, traj.ddq)
    assert acceptance.check(message, ROBOT.limits, HOME, np.zeros(6))[0] == ""
    as_json = decode_joint_trajectory(encode(to_message(traj)))
    assert np.allclose(np.asarray(as_json.q), message.q)
    with pytest.raises(MessageError, match="bytes after the header, expected"):
        decode_joint_trajectory(frame[:-8])
    with pytest.raises(MessageError, match="JointTrajectoryFrame.samples"):
        decode_joint_trajectory(frame.replace(b'"samples":', b'"samples":-', 1))
    nan = bytearray(frame)
    nan[-8:] = np.array([np.nan]).tobytes()
    reason = acceptance.check(decode_joint_trajectory(bytes(nan)), ROBOT.limits, HOME, np.zeros(6))[0]
    assert "is not finite" in reason
