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
