"""The 0/90 edge-panel recipe run end to end: real sim arm and grid driver processes on a
zenoh loopback session, the drape judged from their state streams, the pictures recorded."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drapecell.core.runtime import Runtime

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`
RECIPE = Path(__file__).resolve().parents[2] / "examples" / "recipes" / "edge_panel_0_90.yaml"


def test_edge_panel_0_90_drapes_within_tolerance(tmp_path):
    outcome = Runtime(RECIPE, runs_dir=tmp_path, say=lambda *a: None).run()
    assert outcome.status == "succeeded", outcome.reason
    events = [json.loads(line) for line in (outcome.run_dir / "events.jsonl").read_text().splitlines()]
    step = next(e for e in events if e["event"] == "step_finished")
    quality = step["metrics"]["quality"]
    assert quality["ok"] and quality["contour_offset_max_mm"] < 2.5 and quality["fibre_angle_error_max_deg"] < 3.0
    assert step["metrics"]["released_now"] == step["metrics"]["design"]["active_cups"] == 40
    for name in ("step0_wave.png", "step0_shear.png", "step0_quality.json", "step0_cups.npz"):
        assert (outcome.run_dir / name).stat().st_size > 0
