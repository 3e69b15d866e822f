"""The viewer's and the exports' parts without a cell: figures in pictures, capsule orientation,
camera frames kept at a rate, and a record with camera frames exported to MCAP and .rrd."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from drapecell.core.messages import Humans, Intrinsics, Person, RgbdFrame
from drapecell.core.plots import percent
from arm_sweep import record_arm_sweep
from drapecell.core.record import RunRecord
from drapecell.core.view.scene import _z_to


def _number(text: str) -> float:
    return float(re.fullmatch(r"(-?[\d.]+) %", text).group(1))


def test_a_shortfall_is_never_rounded_away():
    assert percent(0.9989) == "99.9 %"
    assert percent(0.99996) == "99.99 %"
    assert percent(1.0) == "100 %"
    assert percent(0.0) == "0.0 %"


@given(st.floats(min_value=0.0, max_value=1.0, allow_nan=False))
def test_percent_reads_100_only_for_all_and_0_only_for_nothing(fraction):
    shown = _number(percent(fraction))
    assert (shown == 100.0) == (fraction == 1.0)
    assert (shown == 0.0) == (fraction == 0.0)
    assert abs(shown - 100 * fraction) <= 0.05 + 1e-9


@settings(deadline=None)  # the first example pays scipy's first call
@given(st.lists(st.floats(-1, 1, allow_nan=False), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_capsule_rotation_turns_z_onto_the_segment(direction):
    d = np.array(direction) / np.linalg.norm(direction)
    q = _z_to(d[None])[0]
    assert np.allclose(Rotation.from_quat(q).apply([0, 0, 1]), d, atol=1e-6)  # a drawing: a µm is plenty


def _frame(t: float, seq: int, h: int = 6, w: int = 8) -> tuple[RgbdFrame, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seq)
    header = RgbdFrame(
        t=t,
        seq=seq,
        width=w,
        height=h,
        depth_scale=0.001,
        intrinsics=Intrinsics(fx=5.0, fy=5.0, cx=w / 2, cy=h / 2),
        T_world_camera=np.eye(4).tolist(),
    )
    return header, rng.integers(0, 255, (h, w, 3), dtype=np.uint8), rng.integers(500, 3000, (h, w), dtype=np.uint16)


@pytest.fixture
def record_with_camera(tmp_path):
    """A run record as the runtime writes one, with 2 s of a 125 Hz arm, a 15 fps camera kept at 2 Hz, people."""

    record = RunRecord(tmp_path / "runs", "parts")
    record.write_text("recipe.yaml", "version: 1\nname: parts\ncell: {id: sim, robot: ur10}\n")
    record.event("run_created", run_id=record.id, recipe=str(tmp_path / "parts.yaml"))
    t0 = 1.7e9
    record_arm_sweep(record, 250, 0.1, t0)
    camera = record.camera_listener("top", 0.5)
    for k in range(30):
        camera(*_frame(t0 + k / 15, k))
    people = record.humans_listener()
    for k in range(4):
        people(
            Humans(
                t=t0 + k * 0.5,
                seq=k,
                sensor="scripted",
                people=[Person(id="p0", points=[[-2.0 + k * 0.1, 0.4, z] for z in (0.5, 1.0)])] if k % 2 else [],
            )
        )
    record.save_arrays("executed_arm.npz", **record.executed("arm"))
    record.save_arrays("camera_top.npz", **record.camera_frames("top"))
    record.save_arrays("humans.npz", **record.humans())
    record.event("run_finished", status="succeeded")
    record.close()
    return record.dir


def test_camera_frames_are_kept_at_the_chosen_rate(record_with_camera):
    frames = np.load(record_with_camera / "camera_top.npz")
    assert len(frames["t"]) == 4  # 2 s of 15 fps at 2 Hz: frames 0, 8, 16, 24 (≥ 0.5 s apart)
    assert np.all(np.diff(frames["t"]) >= 0.5)
    header, color, depth = _frame(frames["t"][1], int(frames["seq"][1]))
    assert np.array_equal(frames["color"][1], color) and np.array_equal(frames["depth"][1], depth)
    assert frames["T_world_camera"].shape == (4, 4, 4) and frames["intrinsics"].shape == (4, 4)


def test_a_record_with_camera_frames_exports_to_mcap_images(record_with_camera, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from drapecell.core.record_export import export_mcap

    out = tmp_path / "run.mcap"
    counts = export_mcap(record_with_camera, out)
    assert counts["/camera/top/color"] == counts["/camera/top/depth"] == 4
    assert counts["/arm/joint_states"] == counts["/arm/tcp_pose"] == 250 and counts["/perception/humans"] == 4
    frames = np.load(record_with_camera / "camera_top.npz")
    with open(out, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        images = [(c.topic, m) for _, c, _, m in reader.iter_decoded_messages(topics=["/camera/top/color", "/camera/top/depth"])]
    color = [m for topic, m in images if topic.endswith("color")]
    depth = [m for topic, m in images if topic.endswith("depth")]
    assert color[2].encoding == "rgb8" and depth[2].encoding == "16UC1"
    assert np.array_equal(np.frombuffer(bytes(color[2].data), np.uint8).reshape(6, 8, 3), frames["color"][2])
    assert np.array_equal(np.frombuffer(bytes(depth[2].data), "<u2").reshape(6, 8), frames["depth"][2])


def test_a_replayed_record_draws_the_camera_cloud_and_empty_people(record_with_camera, tmp_path):
    from rerun.chunk import RrdReader

    from drapecell.core.record_export import export_rrd

    out = export_rrd(record_with_camera, tmp_path / "run.rrd")
    rows: dict[str, int] = {}
    for chunk in RrdReader(out).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    assert rows["/world/camera/top"] == 4
    assert rows["/world/people/scripted"] == 4  # the empty reports too: a person who left is cleared
    assert rows["/world/arm/shoulder_link_0"] == 250
