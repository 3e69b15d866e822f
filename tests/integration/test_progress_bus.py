"""A run's progress on the bus: what `drapecell run` writes to events.jsonl as planning, executing
and judging progress is published as RunProgress on drapecell/<cell>/run/progress, so a dashboard
on another session sees it (here: a real zenoh session dialling the run's loopback endpoint)."""

from __future__ import annotations

import json
import threading

import pytest

from conftest import ROOT

pytestmark = pytest.mark.integration

DEMO = ROOT / "examples" / "recipes" / "demo_move.yaml"


class Dashboard:
    """A second zenoh session subscribed to the run's progress key, opened as soon as the run says
    where its sim cell listens (before any driver starts, so before any progress exists)."""

    def __init__(self) -> None:
        self.messages: list = []
        self.bus = self._sub = None
        self._lock = threading.Lock()

    def say(self, line: str) -> None:
        if self.bus is None and " on zenoh " in line:
            from drapecell.core.bus import Bus, BusSettings
            from drapecell.core.messages import DEFAULT_CELL, run_progress_key

            endpoint = line.split(" on zenoh ")[1].split()[0]
            self.bus = Bus.open(BusSettings.loopback(connect=[endpoint]))
            self._sub = self.bus.subscribe(run_progress_key(DEFAULT_CELL), self._on_progress)

    def _on_progress(self, _key: str, payload: bytes) -> None:
        from drapecell.core.messages import RunProgress, decode

        with self._lock:
            self.messages.append(decode(RunProgress, payload))

    def close(self) -> None:
        if self._sub is not None:
            self._sub.close()
        if self.bus is not None:
            self.bus.close()


def test_the_runs_progress_events_are_published_on_the_bus_as_they_are_recorded(tmp_path):
    from drapecell.core.runtime import Runtime

    dashboard = Dashboard()
    try:
        outcome = Runtime(DEMO, runs_dir=tmp_path, say=dashboard.say, use_plan_cache=False).run()
    finally:
        dashboard.close()
    assert outcome.status == "succeeded", outcome.reason
    events = [json.loads(line) for line in (outcome.run_dir / "events.jsonl").read_text().splitlines()]
    recorded = [e for e in events if e["event"].endswith("_progress")]
    phases = {e["event"] for e in recorded}
    assert {"planning_progress", "executing_progress"} <= phases, phases
    assert not [e for e in events if e["event"] == "progress_not_published"]
    got = sorted(dashboard.messages, key=lambda m: m.seq)
    # every report, in order, none lost or doubled (the subscriber was there before the first)
    assert [m.seq for m in got] == list(range(len(recorded)))
    for event, message in zip(recorded, got):
        assert message.run_id == outcome.run_id
        assert f"{message.phase}_progress" == event["event"]
        assert message.step == event["step"]
        if message.phase == "planning":
            assert (message.done, message.total) == (event["features_done"], event["features"])
            assert message.skill == event["skill"] and message.strokes == event["strokes"]
            assert message.elapsed_s == event["elapsed_s"]
        else:
            assert (message.done, message.total) == (event["done"], event["total"])
    executing = [m for m in got if m.phase == "executing"]
    # the demo's three moves: each trajectory begun is reported, the last as 1 of 1 in step 2
    assert {m.step for m in executing} == {0, 1, 2} and all(m.done <= m.total for m in executing)
