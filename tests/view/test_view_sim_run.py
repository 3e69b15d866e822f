"""Seeing a sim run: `drapecell run --view` records the live view to an .rrd file that rerun's own
reader reads back; the run record exports to .rrd (replay) and to MCAP that the mcap library reads
back, channel by channel, message for message."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]  # the checkout (tests/skills has a conftest of its own, so not `from conftest`)

pytestmark = pytest.mark.integration

PERSON = ROOT / "examples" / "recipes" / "demo_person.yaml"
MOULD = ROOT / "examples" / "moulds" / "omega_stringer.ply"
LINKS = ("base_link_0", "shoulder_link_0", "upper_arm_link_0", "forearm_link_0", "wrist_1_link_0", "wrist_2_link_0", "wrist_3_link_0")


def cli(*args: str, cwd: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drapecell.core.cli", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def viewed_run(tmp_path_factory):
    """demo_person, shortened, with the omega stringer on the table, run once with the live view
    recording to live.rrd."""
    tmp = tmp_path_factory.mktemp("view")
    text = PERSON.read_text().replace("through: [left, right, left, right, left, right, left, home]", "through: [left, right, left, home]")
    text = text.replace(
        "safety:\n", f"mould:\n  mesh: {MOULD}\n  pose: {{position: [-0.55, -0.3, 0.0], rpy_deg: [0, 0, 90]}}\nsafety:\n", 1
    )
    recipe = tmp / "person_mould.yaml"
    recipe.write_text(text)
    live = tmp / "live.rrd"
    result = cli("run", str(recipe), "--runs-dir", str(tmp / "runs"), "--view", "--view-to", str(live), cwd=tmp)
    assert result.returncode == 0, result.stdout + result.stderr
    run_dir = next(d for d in (tmp / "runs").iterdir() if d.is_dir())
    return {"dir": run_dir, "live": live, "stdout": result.stdout, "tmp": tmp}


def read_rrd(path: Path) -> dict[str, dict]:
    """Per entity: its static components, and its rows on the ``time`` timeline (ns, component columns)."""
    from rerun.chunk import RrdReader

    entities: dict[str, dict] = defaultdict(lambda: {"static": set(), "times": [], "columns": defaultdict(list)})
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        entry = entities[chunk.entity_path]
        if chunk.is_static:
            entry["static"].update(n for n in batch.schema.names if ":" in n)
            for name in batch.schema.names:
                if ":" in name:
                    entry["columns"][name] += batch.column(name).to_pylist()
            continue
        if "time" not in batch.schema.names:
            continue
        entry["times"] += [v.value for v in batch.column("time")]  # ns since the epoch
        for name in batch.schema.names:
            if ":" in name:
                entry["columns"][name] += batch.column(name).to_pylist()
    for entry in entities.values():
        order = np.argsort(entry["times"], kind="stable")
        entry["times"] = np.asarray(entry["times"], dtype=np.int64)[order]
        entry["columns"] = {k: ([v[i] for i in order] if len(v) == len(order) else v) for k, v in entry["columns"].items()}
    return dict(entities)


def ns(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)


def is_subset(times_ns: np.ndarray, of_s, tolerance_ns: int = 1000) -> bool:
    reference = np.sort(ns(of_s))
    idx = np.clip(np.searchsorted(reference, times_ns), 1, len(reference) - 1)
    nearest = np.minimum(np.abs(reference[idx] - times_ns), np.abs(reference[idx - 1] - times_ns))
    return bool(np.all(nearest <= tolerance_ns))


def events(run_dir: Path) -> list[dict]:
    return [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_the_run_prints_its_sim_cells_endpoint(viewed_run):
    match = re.search(r"sim cell 'sim' on zenoh (tcp/127\.0\.0\.1:\d+)", viewed_run["stdout"])
    assert match, viewed_run["stdout"]
    assert f"drapecell view --connect {match.group(1)} --cell sim" in viewed_run["stdout"]


@pytest.mark.slow
def test_the_record_keeps_tcp_pose_joint_names_and_people(viewed_run):
    run_dir = viewed_run["dir"]
    executed = np.load(run_dir / "executed_arm.npz")
    assert executed["tcp"].shape == (len(executed["t"]), 7)
    assert list(executed["joint_names"])[0] == "shoulder_pan_joint"
    from drapecell.core.robot import load_robot, pose_from_wire

    robot = load_robot("ur10")
    for k in (0, len(executed["t"]) // 2, -1):  # the driver's TCP is the flange's forward kinematics
        assert np.allclose(pose_from_wire(executed["tcp"][k]), robot.fk(executed["q"][k]), atol=1e-6)
    planned = np.load(run_dir / "planned_step0.npz")
    assert list(planned["joint_names0"]) == list(robot.joint_names) and str(planned["device"]) == "arm"
    humans = np.load(run_dir / "humans.npz")
    assert humans["count"].sum() == len(humans["points"]) == len(humans["person"]) > 0
    assert set(humans["sensor"].tolist()) == {"scripted"}


@pytest.mark.slow
def test_the_live_view_reads_back_with_rerun(viewed_run):
    run_dir = viewed_run["dir"]
    view = read_rrd(viewed_run["live"])
    executed = np.load(run_dir / "executed_arm.npz")
    # the arm: every link's transform at the state rate, at the states' own times
    for link in LINKS:
        entity = view[f"/world/arm/{link}"]
        assert "Asset3D:blob" in entity["static"]
        times = entity["times"]
        # the viewer starts beside the run and joins seconds into it: from then on it drew every state
        joined = ns(executed["t"]) >= times[0]
        assert len(times) >= 0.98 * joined.sum(), (link, len(times), joined.sum())
        assert np.any(executed["trajectory_id"][joined] != ""), "the view saw the arm move"
        assert is_subset(times, executed["t"])
        assert np.median(np.diff(times)) / 1e9 == pytest.approx(1 / 125, rel=0.05)  # 125 Hz state stream
    # the shoulder turns about the base's z axis: its drawn rotation follows the recorded joint 0
    shoulder = view["/world/arm/shoulder_link_0"]
    k = len(shoulder["times"]) // 2
    row = int(np.argmin(np.abs(ns(executed["t"]) - shoulder["times"][k])))
    qx, qy, qz, qw = shoulder["columns"]["Transform3D:quaternion"][k][0]
    yaw = 2 * np.arctan2(qz, qw)
    base_yaw = np.pi  # the UR base frame is turned half a turn about z against the URDF's world
    assert np.angle(np.exp(1j * (yaw - base_yaw - executed["q"][row, 0]))) == pytest.approx(0.0, abs=1e-4)
    # the mould, as the recipe places it
    from drapecell.core.geometry.mesh import load_mesh
    from drapecell.core.robot import pose_from_xyz_rpy

    mould = view["/world/mould"]
    vertices = np.array(mould["columns"]["Mesh3D:vertex_positions"][0])
    mesh = load_mesh(MOULD, pose=pose_from_xyz_rpy([-0.55, -0.3, 0.0], np.radians([0, 0, 90])))
    assert vertices.shape == np.asarray(mesh.vertices).shape
    assert np.allclose(vertices, mesh.vertices, atol=1e-5)
    # the planned TCP path, when the step was ready, starting and ending where the arm did
    ready = next(e for e in events(run_dir) if e["event"] == "step_ready")
    plan = view["/world/plan/step0/tcp"]
    assert is_subset(plan["times"], [ready["t"]])
    strip = np.array(plan["columns"]["LineStrips3D:strips"][0][0])
    assert np.allclose(strip[-1], executed["tcp"][-1][:3], atol=2e-3)
    # the executed TCP path, in strips at the states' times
    strips = [e for name, e in view.items() if name.startswith("/world/executed/")]
    assert len(strips) >= 5 and all(is_subset(e["times"], executed["t"]) for e in strips)
    # people, at the detector's times, and the zones round the arm at heartbeat times
    humans = np.load(run_dir / "humans.npz")
    people = view["/world/people/scripted"]
    # the viewer joins a few seconds into the run (it starts beside it): from then on it drew every report
    joined = ns(humans["t"]) >= people["times"][0]
    assert len(people["times"]) >= 0.98 * joined.sum() and joined.sum() > 100
    assert is_subset(people["times"], humans["t"])
    safety = np.load(run_dir / "safety.npz")
    for zone in ("protective", "reduced"):
        entity = view[f"/world/zones/{zone}"]
        assert len(entity["times"]) > 100 and is_subset(entity["times"], safety["t"])
    # the verdict as a timeline: it went protective while the person stood there
    codes = np.array(view["/safety/zone"]["columns"]["Scalars:scalars"]).ravel()
    assert is_subset(view["/safety/zone"]["times"], safety["t"]) and 2 in codes and 0 in codes


@pytest.mark.slow
def test_replay_exports_every_sample_of_the_record(viewed_run, tmp_path):
    run_dir = viewed_run["dir"]
    out = tmp_path / "replay.rrd"
    result = cli("record", "export", str(run_dir), "--to", "rrd", "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    view = read_rrd(out)
    executed = np.load(run_dir / "executed_arm.npz")
    for link in LINKS:
        assert np.array_equal(np.sort(view[f"/world/arm/{link}"]["times"]), np.sort(ns(executed["t"]))) or is_subset(
            view[f"/world/arm/{link}"]["times"], executed["t"]
        )
        assert len(view[f"/world/arm/{link}"]["times"]) == len(executed["t"])
    safety = np.load(run_dir / "safety.npz")
    assert len(view["/safety/speed_scale"]["times"]) == len(safety["t"])
    humans = np.load(run_dir / "humans.npz")
    assert len(view["/world/people/scripted"]["times"]) == len(humans["t"])
    assert "Mesh3D:vertex_positions" in view["/world/mould"]["static"]


@pytest.mark.slow
def test_mcap_export_reads_back_with_the_mcap_library(viewed_run, tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    run_dir = viewed_run["dir"]
    out = tmp_path / "run.mcap"
    result = cli("record", "export", str(run_dir), "--to", "mcap", "--out", str(out), cwd=tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    executed = np.load(run_dir / "executed_arm.npz")
    safety = np.load(run_dir / "safety.npz")
    humans = np.load(run_dir / "humans.npz")
    planned = np.load(run_dir / "planned_step0.npz")
    trajectories = sum(1 for k in planned.files if re.fullmatch(r"q\d+", k))
    expected = {
        "/arm/joint_states": len(executed["t"]),
        "/arm/tcp_pose": len(executed["t"]),
        "/arm/planned": trajectories,
        "/safety/state": len(safety["t"]),
        "/perception/humans": len(humans["t"]),
        "/events": len(events(run_dir)),
    }
    schemas = {
        "/arm/joint_states": "sensor_msgs/msg/JointState",
        "/arm/tcp_pose": "geometry_msgs/msg/PoseStamped",
        "/arm/planned": "trajectory_msgs/msg/JointTrajectory",
        "/perception/humans": "sensor_msgs/msg/PointCloud2",
    }
    with open(out, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == set(expected)
        counts = {channels_topic: summary.statistics.channel_message_counts[c.id] for channels_topic, c in channels.items()}
        assert counts == expected
        for topic, name in schemas.items():
            schema = summary.schemas[channels[topic].schema_id]
            assert (schema.name, schema.encoding, channels[topic].message_encoding) == (name, "ros2msg", "cdr")
        decoded = defaultdict(list)
        for _schema, channel, message, ros in reader.iter_decoded_messages(topics=list(schemas)):
            decoded[channel.topic].append((message.log_time, ros))
    states = decoded["/arm/joint_states"]
    assert [s[1].name for s in states[:1]] == [list(executed["joint_names"])]
    assert np.allclose([s[1].position for s in states], executed["q"])
    assert [s[0] for s in states] == list(ns(executed["t"]))
    poses = decoded["/arm/tcp_pose"]
    assert np.allclose([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for _, p in poses], executed["tcp"][:, :3])
    trajectory = decoded["/arm/planned"][0][1]
    assert trajectory.joint_names == list(planned["joint_names0"])
    assert np.allclose([p.positions for p in trajectory.points], planned["q0"])
    cloud = decoded["/perception/humans"]
    widths = [c.width for _, c in cloud]
    assert widths == list(humans["count"])
    k = int(np.argmax(widths))
    start = int(np.sum(humans["count"][:k]))
    points = np.frombuffer(bytes(cloud[k][1].data), dtype="<f4").reshape(-1, 3)
    assert np.allclose(points, humans["points"][start : start + widths[k]], atol=1e-6)


@pytest.mark.parametrize(
    "args, says",
    [
        (("record", "export", "no/such/run", "--to", "mcap"), "no such run record"),
        (("record", "export", ".", "--to", "bag"), "expected rrd or mcap"),
        (("view",), "give a RUN_DIR to replay"),
        (("view", "no/such/run", "--to", "out.rrd"), "no such run record"),
        (("view", "--connect", "tcp/127.0.0.1:1", "--to", "picture.png"), "expected viewer, web or a FILE.rrd"),
        (("run", str(PERSON), "--view", "--view-to", "no/such/dir/x.rrd"), "does not exist"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, says):
    result = cli(*args, cwd=tmp_path, timeout=60)
    assert result.returncode == 2, result.stdout + result.stderr
    assert says in result.stderr and "Traceback" not in result.stderr
    assert not any(tmp_path.iterdir()), "nothing half-written"
