"""A driver clock found off the monitor's goes into the run record (events.jsonl), once per change."""

from __future__ import annotations

import json

from drapecell.core.messages import CLOCK_SKEW_REPORT_S, GridState
from drapecell.core.record import RunRecord
from drapecell.core.runtime import clock_skew_listener


def _state(seq: int, offset: float | None) -> GridState:
    return GridState(
        seq=seq, rows=1, cols=1, stroke=[0.0], velocity=[0.0], suction=[False], mode="idle", speed_scale=1.0, clock_offset_s=offset
    )


def test_skew_is_recorded_when_it_starts_and_when_it_is_gone(tmp_path):
    record = RunRecord(tmp_path, "skew")
    listen = clock_skew_listener(record, "grid", "g")
    offsets = [None, 0.001, 0.002, CLOCK_SKEW_REPORT_S + 0.1, 0.9, -0.7, 0.01, 0.02, -0.4]
    for seq, offset in enumerate(offsets):
        listen(_state(seq, offset))
    record.close()
    events = [json.loads(line) for line in (record.dir / "events.jsonl").read_text().splitlines()]
    skew = [(e["event"], e["offset_s"]) for e in events if e["event"].startswith("clock_skew")]
    assert skew == [("clock_skew", round(CLOCK_SKEW_REPORT_S + 0.1, 4)), ("clock_skew_gone", 0.01), ("clock_skew", -0.4)]
    assert all(e["device"] == "g" and e["kind"] == "grid" for e in events if e["event"].startswith("clock_skew"))
