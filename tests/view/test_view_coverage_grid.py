"""Coverage painted on the features and the grid tool's cups and strokes, in a replayed record read
back with rerun's own reader, and in the MCAP export; the grid's posing checked on its own."""

from __future__ import annotations

import json
from collections import defaultdict

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drapecell.core.contact.coverage import Coverage, FeatureSamples
from drapecell.core.messages import GridState
from arm_sweep import record_arm_sweep
from drapecell.core.record import RunRecord
from drapecell.core.tools import SuctionGridSpec, tool_record
from drapecell.core.view.scene import COVERAGE_COLOURS, SUCTION_COLOURS, GridGeometry, grid_from_record

T0 = 1.7e9
GRID = SuctionGridSpec("suction_grid")


def _coverage(fid: str, n: int, covered: np.ndarray, seed: int) -> Coverage:
    points = np.random.default_rng(seed).uniform(-0.5, 0.5, (n, 3))
    weight = np.ones(n)
    return Coverage(fid, float(covered.mean()), covered, FeatureSamples(fid, points, weight))


@pytest.fixture
def grid_record(tmp_path):
    """A record as the runtime writes one: 1 s of a 125 Hz arm holding the suction grid, its
    62.5 Hz state stream (strokes growing, suction on the first row once it is out), and a contact
    step's coverage judged at the end (one feature covered but for one sample, one covered)."""

    record = RunRecord(tmp_path / "runs", "grid")
    record.write_text("recipe.yaml", "version: 1\nname: grid\ncell: {id: sim, robot: ur10}\n")
    record.event("run_created", run_id=record.id, recipe=str(tmp_path / "grid.yaml"))
    record.write_json("tool.json", tool_record(GRID))
    record_arm_sweep(record, 125, 0.2, T0)
    grid = record.grid_listener("grid")
    cups = GRID.rows * GRID.cols
    for k in range(62):
        stroke = np.full(cups, 0.002 * k)
        grid(
            GridState(
                t=T0 + k / 62.5,
                seq=k,
                rows=GRID.rows,
                cols=GRID.cols,
                stroke=stroke.tolist(),
                velocity=[0.0] * cups,
                suction=[(k > 30 and i < GRID.cols) for i in range(cups)],
                mode="running",
                speed_scale=1.0,
            )
        )
    record.save_arrays("executed_arm.npz", **record.executed("arm"))
    record.save_arrays("grid_grid.npz", **record.grid("grid"))
    missed = np.ones(40, bool)
    missed[7] = False
    record.save_coverage(0, {"edge-0": _coverage("edge-0", 40, missed, 1), "area 1": _coverage("area 1", 25, np.ones(25, bool), 2)})
    record.event("step_finished", index=0, skill="roller", status="succeeded")
    record.event("run_finished", status="succeeded")
    record.close()
    return record.dir


def _read(path) -> dict[str, dict]:
    from rerun.chunk import RrdReader

    out: dict[str, dict] = defaultdict(lambda: {"times": [], "columns": defaultdict(list)})
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if "time" not in batch.schema.names:
            continue
        entry = out[chunk.entity_path]
        entry["times"] += [v.value for v in batch.column("time")]
        for name in batch.schema.names:
            if ":" in name:
                entry["columns"][name] += batch.column(name).to_pylist()
    return dict(out)


def _rgb(packed: int) -> tuple[int, int, int]:
    return ((packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255)


def test_replay_paints_coverage_on_the_features_when_it_was_judged(grid_record, tmp_path):
    from drapecell.core.record_export import export_rrd

    view = _read(export_rrd(grid_record, tmp_path / "run.rrd"))
    finished = next(json.loads(line) for line in (grid_record / "events.jsonl").read_text().splitlines() if "step_finished" in line)
    data = np.load(grid_record / "coverage_step0.npz")
    edge = view["/world/coverage/step0/edge-0"]
    assert edge["times"] == [round(finished["t"] * 1e9)]
    assert np.allclose(edge["columns"]["Points3D:positions"][0], data["points0"], atol=1e-6)
    colours = [_rgb(c) for c in edge["columns"]["Points3D:colors"][0]]
    assert colours[7] == COVERAGE_COLOURS[False] and colours.count(COVERAGE_COLOURS[True]) == 39
    area = view["/world/coverage/step0/area_1"]  # a feature id is made one path part
    assert {_rgb(c) for c in area["columns"]["Points3D:colors"][0]} == {COVERAGE_COLOURS[True]}
    lines = [t for t in view["/events"]["columns"]["TextLog:text"] for t in t]
    line = next(t for t in lines if t.startswith("coverage step 0"))
    assert "edge-0 97.5 %" in line and "area 1 100 %" in line


def test_replay_poses_the_grids_cups_by_the_arm_and_the_strokes(grid_record, tmp_path):
    from drapecell.core.record_export import export_rrd
    from drapecell.core.robot import load_robot

    view = _read(export_rrd(grid_record, tmp_path / "run.rrd"))
    strokes = np.load(grid_record / "grid_grid.npz")
    executed = np.load(grid_record / "executed_arm.npz")
    cups = view["/world/grid/grid/cups"]
    assert cups["times"] == [round(t * 1e9) for t in strokes["t"]]  # every state of the grid, at its time
    assert len(view["/world/grid/grid/strokes"]["times"]) == len(strokes["t"])
    robot = load_robot("ur10")
    k = 40
    row = int(np.searchsorted(executed["t"], strokes["t"][k]))
    T = robot.fk(executed["q"][row]) @ GRID.tcp_from_flange
    expected = (GRID.cup_positions() + [0, 0, strokes["stroke"][k][0]]) @ T[:3, :3].T + T[:3, 3]
    assert np.allclose(cups["columns"]["Points3D:positions"][k], expected, atol=1e-5)
    colours = [_rgb(c) for c in cups["columns"]["Points3D:colors"][k]]
    assert colours[: GRID.cols] == [SUCTION_COLOURS[True]] * GRID.cols and colours[GRID.cols] == SUCTION_COLOURS[False]


def test_the_grid_exports_to_mcap_as_joint_states_with_the_cups_names(grid_record, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from drapecell.core.record_export import export_mcap

    counts = export_mcap(grid_record, tmp_path / "run.mcap")
    strokes = np.load(grid_record / "grid_grid.npz")
    assert counts["/grid/joint_states"] == len(strokes["t"]) == 62
    with open(tmp_path / "run.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        states = [m for _, _, _, m in reader.iter_decoded_messages(topics=["/grid/joint_states"])]
    assert states[0].name[:2] == ["cup_r0_c0", "cup_r0_c1"] and len(states[0].name) == GRID.rows * GRID.cols
    assert np.allclose([s.position for s in states], strokes["stroke"])


def test_a_record_without_a_grid_tool_has_no_grid_geometry(tmp_path):
    assert grid_from_record(tmp_path) is None
    (tmp_path / "tool.json").write_text(json.dumps(tool_record(SuctionGridSpec("g", rows=2, cols=3))))
    assert grid_from_record(tmp_path).cups_tcp.shape == (6, 3)
    (tmp_path / "tool.json").write_text(json.dumps({"name": "roller", "kind": "roller", "tcp_from_flange": np.eye(4).tolist()}))
    assert grid_from_record(tmp_path) is None


@settings(deadline=None, max_examples=50)
@given(
    st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=3, max_size=3),
    st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=3, max_size=3),
    st.floats(0.0, 0.15),
)
def test_a_cup_hangs_its_stroke_below_its_pivot_along_the_tools_axis(rpy, xyz, stroke):
    from drapecell.core.limits import GRID_PIVOT_LENGTH_M
    from drapecell.core.robot import pose_from_xyz_rpy

    geometry = GridGeometry(GRID.cup_positions(), np.asarray(GRID.tcp_from_flange), 0.03)
    T_flange = pose_from_xyz_rpy(xyz, rpy)
    cups, pivots = geometry.posed(T_flange, np.full(len(geometry.cups_tcp), stroke))
    axis = (T_flange @ geometry.T_flange_tcp)[:3, 2]
    assert np.allclose(cups - pivots, (GRID_PIVOT_LENGTH_M + stroke) * axis, atol=1e-9)
    # the grid keeps its shape: the cups' pitch does not change with the pose
    assert np.linalg.norm(cups[1] - cups[0]) == pytest.approx(GRID.pitch_m, abs=1e-9)
