"""Seeing drapes on the sim cell: `drapecell run --view` records the live view of a contact run (the
coverage painted on its features once judged) and of a grid run (the cups posed by the arm and the
grid's strokes) to .rrd files that rerun's own reader reads back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_view_sim_run import ROOT, cli, is_subset, ns, read_rrd

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def _viewed(tmp_path_factory, recipe: str) -> dict:
    tmp = tmp_path_factory.mktemp("drape_view")
    live = tmp / "live.rrd"
    result = cli(
        "run",
        str(ROOT / "examples" / "recipes" / recipe),
        "--runs-dir",
        str(tmp / "runs"),
        "--view",
        "--view-to",
        str(live),
        cwd=tmp,
        timeout=900,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next(d for d in (tmp / "runs").iterdir() if d.is_dir())
    return {"dir": run_dir, "live": read_rrd(live)}


def _events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def contact_run(tmp_path_factory):
    """The demo: auto_drape on the omega stringer with the roller."""
    return _viewed(tmp_path_factory, "omega_stringer_auto_drape.yaml")


@pytest.fixture(scope="module")
def grid_run(tmp_path_factory):
    """The FlexDraper wave drape of a 0/90 ply on the edge panel."""
    return _viewed(tmp_path_factory, "edge_panel_0_90.yaml")


def test_the_live_view_paints_coverage_on_the_features_when_it_is_judged(contact_run):
    run_dir, view = contact_run["dir"], contact_run["live"]
    finished = [e for e in _events(run_dir) if e["event"] == "step_finished" and e["metrics"].get("coverage")]
    assert finished, "the demo judges coverage"
    for event in finished:
        i = event["index"]
        data = np.load(run_dir / f"coverage_step{i}.npz")
        features = [str(data[f"feature{k}"]) for k in range(sum(1 for n in data.files if n.startswith("feature")))]
        assert sorted(features) == sorted(event["metrics"]["coverage"])  # the record keeps every judged feature
        for k, fid in enumerate(features):
            assert float(data[f"fraction{k}"]) == pytest.approx(event["metrics"]["coverage"][fid])
            entity = view[f"/world/coverage/step{i}/{fid}"]
            assert list(entity["times"]) == [ns(event["t"])]  # drawn at the instant it was judged
            drawn = np.array(entity["columns"]["Points3D:positions"][0])
            assert np.allclose(drawn, data[f"points{k}"], atol=1e-6)
            green = np.array([(c >> 16) & 255 for c in entity["columns"]["Points3D:colors"][0]]) > 100
            assert np.array_equal(green, data[f"covered{k}"])


def test_the_grids_cups_are_drawn_at_its_state_rate_live_and_every_state_in_replay(grid_run, tmp_path):
    from drapecell.core.limits import GRID_PIVOT_LENGTH_M

    run_dir, view = grid_run["dir"], grid_run["live"]
    strokes = np.load(run_dir / "grid_grid.npz")
    tool = json.loads((run_dir / "tool.json").read_text())
    assert strokes["stroke"].max() > 0.01 and strokes["suction"].any()  # the wave ran: cups came down, held, let go
    # live: the viewer joins seconds into the run and yields the CPU to the cell (it runs at a lower
    # priority), so on a loaded machine it may miss states; what it drew, it drew at the grid's own
    # times and, where it kept up, at the grid's rate
    live = view["/world/grid/grid/cups"]
    assert len(live["times"]) > 100 and is_subset(live["times"], strokes["t"])
    assert np.median(np.diff(live["times"])) / 1e9 == pytest.approx(1 / 62.5, rel=0.05)
    assert len(view["/world/grid/grid/strokes"]["times"]) > 100 and is_subset(view["/world/grid/grid/strokes"]["times"], strokes["t"])
    # replay: every state of the record, each cup hanging its stroke below its pivot
    out = tmp_path / "replay.rrd"
    result = cli("record", "export", str(run_dir), "--to", "rrd", "--out", str(out), cwd=tmp_path, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    replayed = read_rrd(out)
    cups = replayed["/world/grid/grid/cups"]
    assert np.array_equal(cups["times"], np.sort(ns(strokes["t"])))
    k = int(np.argmax(strokes["stroke"].max(axis=1)))  # the deepest moment of the wave
    order = np.argsort(strokes["t"], kind="stable")
    row = int(np.flatnonzero(order == k)[0])
    drawn = np.array(cups["columns"]["Points3D:positions"][row])
    assert drawn.shape == (len(tool["cups_tcp"]), 3)
    arrows = replayed["/world/grid/grid/strokes"]["columns"]
    pivots, reach = np.array(arrows["Arrows3D:origins"][row]), np.array(arrows["Arrows3D:vectors"][row])
    assert np.allclose(pivots + reach, drawn, atol=1e-6)
    assert np.allclose(np.linalg.norm(reach, axis=1), GRID_PIVOT_LENGTH_M + strokes["stroke"][k], atol=1e-5)
