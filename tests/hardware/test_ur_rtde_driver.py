"""The ``cobot/ur_rtde`` driver as a real process, on the unmodified ur-rtde library, against the
stand-in controller of ``ur_controller.py`` (RTDE v2 on 30004, the script port, the dashboard on
29999 — real sockets on a loopback address of its own; no robot is reachable here, and nothing of
the Python API is mocked)."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat, StateWatch, start_process, stop_process
from drapecell.core.cell import Cell, to_message
from drapecell.core.errors import DriverError
from drapecell.core.limits import STOP_TIME_S
from drapecell.core.messages import Ack, CobotState, alive_key, decode, device_key, encode
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot
from drapecell.core.skill import Control, Status
from ur_controller import ControllerProcess, driver_args

pytestmark = pytest.mark.integration

ROBOT = load_robot("ur10")
HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])
LOOKAHEAD_S = 0.1


class TimedStates:
    """The driver's state stream with the monotonic time each message arrived."""

    def __init__(self, bus) -> None:
        self.items: list[tuple[float, CobotState]] = []
        self._lock = threading.Condition()
        self._handle = bus.subscribe(device_key("sim", "cobot", "arm", "state"), self._on)

    def _on(self, _key, payload) -> None:
        state = decode(CobotState, payload)
        with self._lock:
            self.items.append((time.monotonic(), state))
            self._lock.notify_all()

    def first(self, predicate, after: float = 0.0, timeout_s: float = 10.0):
        """The first state (arrival time, state) matching, waiting for it: this subscription may
        hear a state later than another subscriber of the same stream did."""
        with self._lock:
            found = None

            def match():
                nonlocal found
                found = next(((t, s) for t, s in self.items if t >= after and predicate(s)), None)
                return found is not None

            self._lock.wait_for(match, timeout=timeout_s)
            return found

    def close(self) -> None:
        self._handle.close()


@pytest.fixture(params=["e-series"])
def ur_arm(request, bus, tmp_path):
    """The stand-in controller, the ur_rtde driver process on it, and a test heartbeat."""
    controller = ControllerProcess(request.param, q0=HOME.tolist(), unlock_delay_s=0.3)
    heartbeat = Heartbeat(bus)
    log = tmp_path / "driver.log"
    process = start_process(driver_args(controller.host, LOOKAHEAD_S, TEST_SAFETY_TIMEOUT_S, bus.listen_endpoints()[0]), log)
    cell = Cell(bus, "sim")
    watch = StateWatch(bus, "sim", "arm")
    timed = TimedStates(bus)
    try:
        cell.wait_alive(
            [alive_key("sim", "cobot", "arm")], 60.0, lambda: "" if process.poll() is None else f"driver exited: {log.read_text()}"
        )
        watch.wait(lambda s: s.mode == "idle" and s.reason == "", what="idle with a heartbeat")
        yield cell, watch, heartbeat, controller, process, timed
    finally:
        stop_process(process)
        timed.close()
        watch.close()
        heartbeat.close()
        cell.close()
        controller.close()


def move_from(q_start, delta, fraction=0.5):
    return rest_to_rest(q_start, np.asarray(q_start) + np.asarray(delta), ROBOT.limits.scaled(fraction), 0.002)


def reset_when_allowed(arm, watch, attempts: int = 40) -> None:
    """Reset as the runtime does once the cause is gone; the controller refuses to unlock in its
    first moments after the stop, and the driver may not have heard the clearing heartbeat yet."""
    for _ in range(attempts):
        try:
            arm.reset()
            return
        except DriverError as exc:
            if "cause persists" not in str(exc) and "refused to unlock" not in str(exc):
                raise
            seq = watch.latest().seq
            watch.wait(lambda s: s.seq >= seq + 5, what="more states")
    raise AssertionError("reset kept being refused")


@pytest.mark.parametrize("ur_arm", ["e-series", "cb3"], indirect=True)
def test_a_trajectory_streams_by_servoj_at_the_controllers_rate_and_ends_with_servostop(ur_arm):
    cell, watch, _, controller, _, _ = ur_arm
    start = np.asarray(watch.latest().q)
    assert np.allclose(start, HOME, atol=1e-9), "the state is the controller's actual joints"
    traj = move_from(start, [0.4, -0.2, 0.3, 0.0, 0.2, -0.3])
    t0 = time.monotonic()
    outcome = cell.cobot("arm").execute(traj, Control())
    assert outcome.status is Status.SUCCEEDED, outcome.reason
    # every stretch of streaming ends with servoStop; on a loaded machine a heartbeat gap can hold
    # the trajectory mid-way (a stop ramp, servoStop, then reset and resume), so there may be more
    # than one stretch: the stream ends at the servoStop after the last servoJ
    stops = [controller.wait_event("servo_stop", after=t0)]
    while [e for e in controller.events("servoj") if e.t > stops[-1].t]:
        stops.append(controller.wait_event("servo_stop", after=stops[-1].t + 1e-9))
    servo = [e for e in controller.events("servoj") if t0 <= e.t <= stops[-1].t]
    period = 1.0 / controller.rate_hz
    # the rate is the controller's (servoJ's t is its period); the stream's timing figures are
    # bench/bench_ur_rtde.py's: this machine's load decides them, not the driver
    assert servo and all(e.data["t"] == pytest.approx(period) and e.data["lookahead"] == LOOKAHEAD_S for e in servo)
    # the path clock steps one control period a cycle: the trajectory plays in its own time at
    # either rate (stepping one 2 ms sample a cycle played it 4× slow at 125 Hz); a hold's pause
    # between stretches is not streaming time
    starts = [t0] + [stop.t for stop in stops[:-1]]
    stretches = [[e for e in servo if start < e.t <= stop.t] for start, stop in zip(starts, stops)]
    streamed_s = sum(stretch[-1].t - stretch[0].t for stretch in stretches if stretch)
    assert streamed_s < 2.0 * traj.duration + 0.5 * len(stops), (streamed_s, traj.duration, len(stops))
    # the streamed targets are the trajectory; the arm ends on its goal, at rest
    assert np.allclose(servo[-1].data["q"], traj.q[-1], atol=1e-9)
    snap = controller.snapshot()
    assert np.allclose(snap["q"], traj.q[-1], atol=2e-3) and np.max(np.abs(snap["dq"])) < 1e-2
    assert not snap["servoing"]
    # the state stream shows the arm on the goal with the trajectory over (states published before
    # the snapshot may still be arriving; a heartbeat gap of this machine's may latch the idle arm)
    watch.wait(
        lambda s: s.trajectory_id is None and s.mode in ("idle", "protective_stop") and np.allclose(s.q, traj.q[-1], atol=2e-3),
        what="the trajectory over, the arm on the goal",
    )


def test_a_protective_stop_is_reported_at_once_latched_and_unlocked_only_by_reset(ur_arm):
    cell, watch, heartbeat, controller, _, timed = ur_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0], fraction=0.6)
    arm = cell.cobot("arm")
    result = {}
    runner = threading.Thread(target=lambda: result.setdefault("outcome", arm.execute(traj, Control())))
    runner.start()
    watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.3, what="moving")
    controller.protective_stop("test: collision")
    stopped_at = controller.wait_event("protective_stop_sent").t
    runner.join(timeout=30.0)
    assert result["outcome"].status is Status.FAILED and "protective stop" in result["outcome"].reason
    # the outcome (progress) can arrive before the fault state that the driver publishes after it
    watch.wait(lambda s: s.mode == "fault" and "protective stop" in s.reason, what="the fault state")
    seen = timed.first(lambda s: s.mode == "fault" and "protective stop" in s.reason)
    assert seen is not None, sorted({(s.mode, s.reason) for _, s in timed.items})
    latency_s = seen[0] - stopped_at
    # the driver sees it in the cycle after the controller sent it; then one bus hop
    assert latency_s < 1.0 / controller.rate_hz + 0.05, latency_s
    # latched: nothing but the reset unlocks it, and the driver moves nothing meanwhile …
    assert not [e for e in controller.events("dashboard") if e.data["command"] == "unlock protective stop"]
    seq = watch.latest().seq
    held = watch.wait(lambda s: s.seq > seq + 5, what="more states")
    assert held.mode == "fault"
    again = send(cell, move_from(np.asarray(held.q), [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]))
    assert not again.accepted and "protective stop" in again.reason
    # … and only the runtime's reset unlocks it, through the dashboard, then restarts the program
    scripts_before = controller.snapshot()["scripts"]
    reset_when_allowed(arm, watch)
    unlocks = [e for e in controller.events("dashboard") if e.data["command"] == "unlock protective stop"]
    assert unlocks and controller.snapshot()["safety_mode"] == 1
    assert controller.snapshot()["scripts"] == scripts_before + 1
    idle = watch.wait(lambda s: s.mode == "idle", what="idle after the reset")
    after = move_from(np.asarray(idle.q), [-0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert arm.execute(after, Control()).status is Status.SUCCEEDED


def test_a_missing_heartbeat_stops_the_arm_through_servostop_within_the_failsafe_time(ur_arm):
    cell, watch, heartbeat, controller, _, _ = ur_arm
    start = np.asarray(watch.latest().q)
    traj = move_from(start, [1.2, 0.0, 0.0, 0.0, 0.0, 0.0], fraction=0.8)
    assert send(cell, traj).accepted
    watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.5, what="moving fast")
    silent_at = time.monotonic()
    heartbeat.go_silent()
    stop = controller.wait_event("servo_stop", after=silent_at)
    elapsed = stop.t - silent_at
    # fail-safe time: the heartbeat timeout, the jerk-limited stop, servoJ's lookahead to settle
    assert elapsed < TEST_SAFETY_TIMEOUT_S + STOP_TIME_S + 5 * LOOKAHEAD_S, elapsed
    assert stop.data["dq"] < 2e-2, (elapsed, stop, watch.wait(lambda s: s.mode not in ("running", "stopping")))
    latched = watch.wait(lambda s: s.mode == "protective_stop", what="latched")
    assert "heartbeat" in latched.reason
    assert not controller.snapshot()["servoing"]


def test_an_emergency_stop_needs_a_person_and_exit_ends_the_program(ur_arm, tmp_path):
    cell, watch, _, controller, process, _ = ur_arm
    controller.emergency_stop()
    watch.wait(lambda s: s.mode == "fault" and "emergency stop" in s.reason, what="e-stop fault")
    with pytest.raises(DriverError, match="needs a person"):
        cell.cobot("arm").reset()
    controller.release_emergency_stop()
    import dashboard_client  # the person at the pendant: power on, release the brakes

    pendant = dashboard_client.DashboardClient(controller.host)
    pendant.connect()
    pendant.powerOn()
    pendant.brakeRelease()
    pendant.disconnect()
    assert controller.snapshot()["robot_mode"] == 7, controller.events("dashboard")
    reset_when_allowed(cell.cobot("arm"), watch)
    idle = watch.wait(lambda s: s.mode == "idle", what="idle after the reset")
    after = move_from(np.asarray(idle.q), [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    outcome = cell.cobot("arm").execute(after, Control())
    assert outcome.status is Status.SUCCEEDED, (
        outcome.reason,
        [(e.kind, e.data) for e in controller.events() if e.kind not in ("servoj", "dashboard")],
    )
    t0 = time.monotonic()
    stop_process(process)
    assert process.returncode == 0
    kinds = [e.kind for e in controller.events() if e.t >= t0]
    assert "servo_stop" in kinds and "program_stopped" in kinds
    assert kinds.index("servo_stop") < kinds.index("program_stopped")


def send(cell, traj) -> Ack:
    return decode(Ack, cell.bus.request(device_key("sim", "cobot", "arm", "execute"), encode(to_message(traj))))


def test_bad_or_unreachable_controller_is_one_line_exit_2(tmp_path):
    missing = start_process(["driver", "cobot", "--backend", "ur_rtde"], tmp_path / "a.log")
    assert missing.wait(timeout=60) == 2
    assert (tmp_path / "a.log").read_text().strip().splitlines() == ["error: cobot/ur_rtde --option host: required"]
    nobody = start_process(["driver", "cobot", "--backend", "ur_rtde", "--option", "host=127.254.254.253"], tmp_path / "b.log")
    assert nobody.wait(timeout=60) == 2
    lines = [line for line in (tmp_path / "b.log").read_text().splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "cannot take control of the arm at 127.254.254.253" in lines[0], (tmp_path / "b.log").read_text()
