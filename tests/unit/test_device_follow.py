"""The proxies' rule for a trajectory refused because of a heartbeat gap (core/device_follow):
reset once and send again only when the gap is over, never for another latch, never twice."""

from __future__ import annotations

import threading

import pytest

from drapecell.core.device_follow import resume_after_pause, send_trajectory
from drapecell.core.errors import DriverError
from drapecell.core.messages import Ack

GAP = "protective stop latched (safety heartbeat missing for 0.105 s (timeout 0.100 s)); reset first"


class FakeBus:
    def __init__(self, acks: list[Ack]) -> None:
        self.acks, self.sent = list(acks), 0

    def command(self, key, message, timeout_s):
        self.sent += 1
        return self.acks.pop(0)


class FakeCell:
    def __init__(self, acks: list[Ack], safety_problem: str = "") -> None:
        self.bus, self._problem = FakeBus(acks), safety_problem

    def safety_problem(self) -> str:
        return self._problem

    def lost(self) -> str:
        return ""


class FakeProxy:
    kind, name = "grid", "grid"

    def __init__(self, cell: FakeCell) -> None:
        self.cell, self.resets = cell, 0
        self._changed = threading.Condition()

    def reset(self) -> None:
        self.resets += 1


def test_a_refusal_for_a_gap_that_is_over_is_reset_once_and_sent_again():
    proxy = FakeProxy(FakeCell([Ack(accepted=False, reason=GAP), Ack(accepted=True)]))
    send_trajectory(proxy, "k", Ack(accepted=True), "t1")
    assert proxy.resets == 1 and proxy.cell.bus.sent == 2


@pytest.mark.parametrize(
    "refusal, problem",
    [
        (GAP, "the safety heartbeat is 0.300 s old"),  # the gap is not over: the driver's latch stands
        ("protective stop latched (stop requested: operator); reset first", ""),  # a person's stop is theirs to clear
        ("busy: trajectory t0 is executing", ""),
    ],
)
def test_other_refusals_are_not_reset_and_name_the_device_and_the_reason(refusal, problem):
    proxy = FakeProxy(FakeCell([Ack(accepted=False, reason=refusal)], problem))
    with pytest.raises(DriverError, match=r"grid 'grid' rejected trajectory t1: .*" + refusal[:20].replace("(", r"\(")):
        send_trajectory(proxy, "k", Ack(accepted=True), "t1")
    assert proxy.resets == 0 and proxy.cell.bus.sent == 1


def test_a_second_refusal_after_the_reset_is_the_answer():
    proxy = FakeProxy(FakeCell([Ack(accepted=False, reason=GAP), Ack(accepted=False, reason=GAP)]))
    with pytest.raises(DriverError, match="heartbeat missing"):
        send_trajectory(proxy, "k", Ack(accepted=True), "t1")
    assert proxy.resets == 1 and proxy.cell.bus.sent == 2


class PausedProxy(FakeProxy):
    """Answers resume with ``refusal`` until it is reset."""

    def __init__(self, cell: FakeCell, refusal: str) -> None:
        super().__init__(cell)
        self.refusal, self.commands = refusal, []

    def _command(self, leaf: str, reason: str = "") -> None:
        self.commands.append(leaf)
        if leaf == "reset":
            self.refusal = ""
        elif leaf == "resume" and self.refusal:
            raise DriverError(f"grid 'grid' refused resume: {self.refusal}")


def test_resuming_a_pause_that_a_gap_latched_resets_first_only_when_the_gap_is_over():
    proxy = PausedProxy(FakeCell([]), GAP.replace("; reset first", ""))
    resume_after_pause(proxy)
    assert proxy.commands == ["resume", "reset", "resume"]
    stopped = PausedProxy(FakeCell([]), "protective stop latched (stop requested: operator)")
    with pytest.raises(DriverError, match="stop requested"):
        resume_after_pause(stopped)
    assert stopped.commands == ["resume"]
    silent = PausedProxy(FakeCell([], "the safety heartbeat is 0.300 s old"), GAP)
    with pytest.raises(DriverError, match="heartbeat missing"):
        resume_after_pause(silent)


SAFETY_LATCH = "protective stop latched (safety stop: person at 1.21 m, inside the protective separation 1.23 m); reset first"


class ScriptedArm(FakeProxy):
    """A device executing one trajectory whose answers the test scripts: ``on_pause`` and
    ``on_resume`` say what the driver does with those commands."""

    def __init__(self, cell: FakeCell) -> None:
        super().__init__(cell)
        self._progress: dict = {}
        self.commands: list[str] = []
        self.on_pause = lambda: None
        self.on_resume = lambda: None
        self.held_reason = ""

    @property
    def _state_at(self) -> float:  # the driver's states keep coming
        import time

        return time.monotonic()

    def report(self, status: str, reason: str = "") -> None:
        from types import SimpleNamespace

        with self._changed:
            seq = self._progress["t1"].seq + 1 if "t1" in self._progress else 0
            self._progress["t1"] = SimpleNamespace(status=status, reason=reason, seq=seq, index=0, total=10)
            self._changed.notify_all()

    def _command(self, leaf: str, reason: str = "") -> None:
        self.commands.append(leaf)
        {"pause": self.on_pause, "resume": self.on_resume, "reset": lambda: None}[leaf]()


class SafetyCell(FakeCell):
    def __init__(self) -> None:
        super().__init__([])
        self.person = threading.Event()

    def safety_problem(self) -> str:
        return "safety stop: person at 1.21 m" if self.person.is_set() else ""


def _follow_in_thread(arm, control, statuses):
    from drapecell.core.device_follow import follow

    out: list = []

    def on_status(status, reason=""):
        statuses.append((status, reason))

    def run():
        try:
            out.append(follow(arm, "t1", control, on_status))
        except DriverError as exc:
            out.append(exc)

    thread = threading.Thread(target=run)
    thread.start()
    return thread, out


def test_a_pause_that_arrives_as_the_trajectory_ends_holds_the_next_one_until_resume():
    """The driver answers "nothing is executing" (the trajectory ended as the pause went out): the
    trajectory's end is reported, not a failure, and the next one is held until resume."""
    from drapecell.core.device_follow import hold_while_paused
    from drapecell.core.skill import Control, Status

    arm = ScriptedArm(FakeCell([]))
    arm.report("running")

    def ended_first():
        arm.report("succeeded")
        raise DriverError("cobot 'arm' refused pause: nothing is executing")

    arm.on_pause = ended_first
    control, statuses = Control(), []
    control.pause()
    thread, out = _follow_in_thread(arm, control, statuses)
    thread.join(timeout=30)
    assert out and out[0].status is Status.SUCCEEDED and arm.commands == ["pause"]

    held = threading.Event()
    result: list = []

    def on_status(status, reason=""):
        statuses.append((status, reason))
        held.set()

    waiter = threading.Thread(target=lambda: result.append(hold_while_paused(arm, control, on_status)))
    waiter.start()
    assert held.wait(timeout=30) and statuses[-1] == (Status.PAUSED, "paused on request")
    assert waiter.is_alive()  # still holding: nothing is sent while paused
    control.resume()
    waiter.join(timeout=30)
    assert result == [None]
    aborted = Control()
    aborted.pause()
    aborted.abort("operator stop")
    assert hold_while_paused(arm, aborted) == "operator stop"


def test_a_resume_refused_for_a_safety_stop_that_latched_the_paused_arm_waits_for_the_cell_to_clear():
    """A person walked in while the arm stood paused: the driver latched the monitor's stop and
    refuses the resume. The trajectory is held as for any safety stop, then reset and resumed once
    the monitor has said "go" for RESUME_AFTER_CLEAR_S; an operator's own stop is not cleared so."""
    from drapecell.core.skill import Control, Status

    cell = SafetyCell()
    arm = ScriptedArm(cell)
    arm.report("running")
    control, statuses = Control(), []
    paused = threading.Event()
    arm.on_pause = lambda: (arm.report("paused", "paused on request"), paused.set())
    latched = {"reason": SAFETY_LATCH}

    def on_resume():
        if latched["reason"]:
            raise DriverError(f"cobot 'arm' refused resume: {latched['reason']}")
        arm.report("running")
        arm.report("succeeded")

    arm.on_resume = on_resume
    real_command = arm._command

    def command(leaf, reason=""):
        if leaf == "reset" and not cell.person.is_set():
            latched["reason"] = ""
        real_command(leaf, reason)

    arm._command = command
    control.pause()
    cell.person.set()
    thread, out = _follow_in_thread(arm, control, statuses)
    assert paused.wait(timeout=30)
    control.resume()  # refused: the person is in the zone
    cell.person.clear()  # the person leaves; the monitor says go
    thread.join(timeout=30)
    assert out and out[0].status is Status.SUCCEEDED, (out, statuses, arm.commands)
    assert arm.commands[:2] == ["pause", "resume"] and arm.commands[-2:] == ["reset", "resume"]
    assert any(s is Status.PAUSED and "safety stop" in r for s, r in statuses) and statuses[-1][0] is Status.RUNNING

    operator = ScriptedArm(SafetyCell())
    operator.report("running")
    operator.on_pause = lambda: operator.report("paused", "paused on request")

    def refuse():
        raise DriverError("cobot 'arm' refused resume: protective stop latched (stop requested: operator); reset first")

    operator.on_resume = refuse
    control2, statuses2 = Control(), []
    control2.pause()
    thread2, out2 = _follow_in_thread(operator, control2, statuses2)
    control2.resume()
    thread2.join(timeout=30)
    assert isinstance(out2[0], DriverError) and "stop requested: operator" in str(out2[0])
    assert operator.commands.count("reset") == 0  # a person's own stop is theirs to clear


def test_an_idle_arm_latched_by_a_safety_stop_between_trajectories_holds_the_run_until_the_cell_is_clear():
    """A person walked in while the arm stood between two trajectories: the driver latched the
    monitor's stop and refuses the next one. With the run's control the send waits (reported as
    paused), resets once the monitor has said "go" for RESUME_AFTER_CLEAR_S and sends again; an
    abort meanwhile ends it with nothing sent; without control (a synchronised start) it is refused."""
    from drapecell.core.skill import Control, Status

    cell = SafetyCell()
    cell.bus = FakeBus([Ack(accepted=False, reason=SAFETY_LATCH), Ack(accepted=True)])
    proxy = FakeProxy(cell)
    proxy.held_reason = ""
    resets_with_person: list[bool] = []
    proxy.reset = lambda: resets_with_person.append(cell.person.is_set())
    cell.person.set()
    held = threading.Event()
    statuses: list = []

    def on_status(status, reason=""):
        statuses.append((status, reason))
        held.set()

    result: list = []
    sender = threading.Thread(target=lambda: result.append(send_trajectory(proxy, "k", Ack(accepted=True), "t2", Control(), on_status)))
    sender.start()
    assert held.wait(timeout=30) and statuses[0][0] is Status.PAUSED and "safety stop" in statuses[0][1]
    assert sender.is_alive() and cell.bus.sent == 1  # held: nothing sent again while the person is there
    cell.person.clear()
    sender.join(timeout=30)
    assert result == [None] and resets_with_person == [False] and cell.bus.sent == 2

    aborted = SafetyCell()
    aborted.bus = FakeBus([Ack(accepted=False, reason=SAFETY_LATCH)])
    aborted.person.set()
    control = Control()
    control.abort("operator stop")
    assert send_trajectory(FakeProxy(aborted), "k", Ack(accepted=True), "t2", control) == "operator stop"
    assert aborted.bus.sent == 1

    synchronised = SafetyCell()
    synchronised.bus = FakeBus([Ack(accepted=False, reason=SAFETY_LATCH)])
    with pytest.raises(DriverError, match="safety stop"):
        send_trajectory(FakeProxy(synchronised), "k", Ack(accepted=True), "t2")
