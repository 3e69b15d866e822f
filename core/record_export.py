"""A run record in the formats robotics tools open: MCAP (Foxglove, ROS 2 tooling) and rerun's ``.rrd``.

MCAP channels use ROS 2 message definitions (CDR encoded) where a standard message exists, and
JSON with a JSON schema where none does:

=============================  ==================================  ==============================
channel                        schema                              one message per
=============================  ==================================  ==============================
``/<arm>/joint_states``        ``sensor_msgs/msg/JointState``      state sample of ``executed_<arm>.npz``
``/<arm>/tcp_pose``            ``geometry_msgs/msg/PoseStamped``   state sample with a TCP pose (frame ``base``)
``/<arm>/planned``             ``trajectory_msgs/msg/JointTrajectory``  planned trajectory (``planned_step<i>.npz``)
``/<grid>/joint_states``       ``sensor_msgs/msg/JointState``      state sample of ``grid_<grid>.npz`` (a cup's stroke [m] as its position)
``/safety/state``              JSON ``drapecell.SafetyState``      sample of ``safety.npz``
``/perception/humans``         ``sensor_msgs/msg/PointCloud2``     message of ``humans.npz`` (frame ``world``)
``/camera/<name>/color|depth`` ``sensor_msgs/msg/Image``           frame of ``camera_<name>.npz`` (rgb8, 16UC1)
``/events``                    JSON ``drapecell.Event``            line of ``events.jsonl``
=============================  ==================================  ==============================

Log and publish times are the senders' clocks (ns since the UNIX epoch); a planned trajectory is
logged when its step was ready. Files are written to a temporary name and renamed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .view.replay import load_arrays, check_run_dir, read_events

_SEP = "\n" + "=" * 80 + "\n"
_TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec"
_HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id"
# ROS 2 message definitions (the interfaces' fields, with their dependencies, as rosbag2 stores them)
MSGDEFS = {
    "sensor_msgs/msg/JointState": _SEP.join(
        ["std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort", _HEADER, _TIME]
    ),
    "geometry_msgs/msg/PoseStamped": _SEP.join(
        [
            "std_msgs/Header header\ngeometry_msgs/Pose pose",
            _HEADER,
            _TIME,
            "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
            "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z",
            "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
        ]
    ),
    "trajectory_msgs/msg/JointTrajectory": _SEP.join(
        [
            "std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points",
            _HEADER,
            _TIME,
            "MSG: trajectory_msgs/JointTrajectoryPoint\nfloat64[] positions\nfloat64[] velocities\nfloat64[] accelerations\n"
            "float64[] effort\nbuiltin_interfaces/Duration time_from_start",
            "MSG: builtin_interfaces/Duration\nint32 sec\nuint32 nanosec",
        ]
    ),
    "sensor_msgs/msg/PointCloud2": _SEP.join(
        [
            "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\nbool is_bigendian\n"
            "uint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense",
            _HEADER,
            _TIME,
            "MSG: sensor_msgs/PointField\nuint8 INT8 = 1\nuint8 UINT8 = 2\nuint8 INT16 = 3\nuint8 UINT16 = 4\n"
            "uint8 INT32 = 5\nuint8 UINT32 = 6\nuint8 FLOAT32 = 7\nuint8 FLOAT64 = 8\n"
            "string name\nuint32 offset\nuint8 datatype\nuint32 count",
        ]
    ),
    "sensor_msgs/msg/Image": _SEP.join(
        [
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data",
            _HEADER,
            _TIME,
        ]
    ),
}
JSON_SCHEMAS = {
    "drapecell.SafetyState": {
        "type": "object",
        "properties": {
            "seq": {"type": "integer"},
            "zone": {"type": "string", "enum": ["clear", "reduced", "protective"]},
            "speed_scale": {"type": "number"},
            "stop": {"type": "boolean"},
            "min_distance": {"type": ["number", "null"], "description": "[m], null when nobody is seen"},
            "separation_required": {"type": "number", "description": "[m]"},
        },
    },
    "drapecell.Event": {
        "type": "object",
        "properties": {"event": {"type": "string"}, "t": {"type": "number"}},
        "additionalProperties": True,
    },
}
POINT_FIELDS = [{"name": n, "offset": 4 * i, "datatype": 7, "count": 1} for i, n in enumerate("xyz")]  # FLOAT32


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _stamp(t: float) -> dict:
    ns = _ns(t)
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


class _McapOut:
    """One MCAP writer with a channel per topic, registered on first use; counts messages per topic."""

    def __init__(self, stream) -> None:
        from mcap.writer import CompressionType, Writer
        from mcap_ros2.writer import serialize_dynamic

        self._serialize_dynamic = serialize_dynamic
        self.writer = Writer(stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="ros2", library="drapecell")
        self._schemas: dict[str, tuple[int, object]] = {}
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = {}

    def _schema(self, name: str) -> tuple[int, object]:
        if name not in self._schemas:
            if name in MSGDEFS:
                schema_id = self.writer.register_schema(name, "ros2msg", MSGDEFS[name].encode())
                self._schemas[name] = (schema_id, self._serialize_dynamic(name, MSGDEFS[name])[name])
            else:
                schema_id = self.writer.register_schema(name, "jsonschema", json.dumps(JSON_SCHEMAS[name]).encode())
                self._schemas[name] = (schema_id, lambda m: json.dumps(m, default=str).encode())
        return self._schemas[name]

    def write(self, topic: str, schema: str, message: dict, t: float) -> None:
        schema_id, encode = self._schema(schema)
        if topic not in self._channels:
            self._channels[topic] = self.writer.register_channel(topic, "cdr" if schema in MSGDEFS else "json", schema_id)
            self.counts[topic] = 0
        self.writer.add_message(
            self._channels[topic], log_time=_ns(t), data=encode(message), publish_time=_ns(t), sequence=self.counts[topic]
        )
        self.counts[topic] += 1

    def finish(self) -> None:
        self.writer.finish()


def export_mcap(run_dir: Path, out: Path) -> dict[str, int]:
    """Write ``run_dir``'s record as MCAP to ``out``; returns the message count of every channel."""
    run_dir = check_run_dir(run_dir)
    tmp = out.with_name(f".{out.name}.tmp")
    with open(tmp, "wb") as stream:
        mcap = _McapOut(stream)
        _write_mcap(run_dir, mcap)
        mcap.finish()
    os.replace(tmp, out)
    return mcap.counts


def _cup_names(run_dir: Path, cups: int) -> list[str]:
    """The grid's actuator names (``cup_r<row>_c<col>``, as its driver's limits name them) when the
    record's ``tool.json`` gives its rows and columns, else ``cup<i>``."""
    from .draping.grid_model import GridModel

    try:
        tool = json.loads((run_dir / "tool.json").read_text(encoding="utf-8"))
        names = list(GridModel(rows=int(tool["rows"]), cols=int(tool["cols"])).names())
    except (OSError, ValueError, KeyError, TypeError):
        names = []
    return names if len(names) == cups else [f"cup{i}" for i in range(cups)]


def _write_mcap(run_dir: Path, mcap: _McapOut) -> None:
    events = read_events(run_dir)
    for path in sorted(run_dir.glob("executed_*.npz")):
        arm = path.stem[len("executed_") :]
        ex = load_arrays(path)
        names = [str(n) for n in ex["joint_names"]] if "joint_names" in ex else [f"joint{j}" for j in range(ex["q"].shape[1])]
        for k, t in enumerate(ex["t"]):
            header = {"stamp": _stamp(t), "frame_id": "base"}
            mcap.write(
                f"/{arm}/joint_states",
                "sensor_msgs/msg/JointState",
                {"header": header, "name": names, "position": ex["q"][k].tolist(), "velocity": ex["dq"][k].tolist(), "effort": []},
                t,
            )
            if "tcp" in ex:
                x, y, z, qx, qy, qz, qw = (float(v) for v in ex["tcp"][k])
                mcap.write(
                    f"/{arm}/tcp_pose",
                    "geometry_msgs/msg/PoseStamped",
                    {"header": header, "pose": {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}},
                    t,
                )
    for path in sorted(run_dir.glob("grid_*.npz")):
        grid = path.stem[len("grid_") :]
        g = load_arrays(path)
        names = _cup_names(run_dir, g["stroke"].shape[1])
        for k, t in enumerate(g["t"]):
            mcap.write(
                f"/{grid}/joint_states",
                "sensor_msgs/msg/JointState",
                {
                    "header": {"stamp": _stamp(t), "frame_id": grid},
                    "name": names,
                    "position": g["stroke"][k].tolist(),
                    "velocity": [],
                    "effort": [],
                },
                t,
            )
    ready = {int(e["index"]): float(e["t"]) for e in events if e.get("event") == "step_ready"}
    for index in sorted(ready):
        planned = load_arrays(run_dir / f"planned_step{index}.npz")
        if planned is None:
            continue
        device = str(planned.get("device", "arm"))
        k = 0
        while f"q{k}" in planned:
            q, dq, ddq, dt = planned[f"q{k}"], planned[f"dq{k}"], planned[f"ddq{k}"], float(planned[f"dt{k}"])
            names = [str(n) for n in planned[f"joint_names{k}"]] if f"joint_names{k}" in planned else []
            points = [
                {
                    "positions": q[i].tolist(),
                    "velocities": dq[i].tolist(),
                    "accelerations": ddq[i].tolist(),
                    "effort": [],
                    "time_from_start": _stamp(i * dt),
                }
                for i in range(len(q))
            ]
            mcap.write(
                f"/{device}/planned",
                "trajectory_msgs/msg/JointTrajectory",
                {"header": {"stamp": _stamp(ready[index]), "frame_id": "base"}, "joint_names": names, "points": points},
                ready[index],
            )
            k += 1
    safety = load_arrays(run_dir / "safety.npz")
    if safety is not None:
        for k, t in enumerate(safety["t"]):
            distance = float(safety["min_distance"][k])
            mcap.write(
                "/safety/state",
                "drapecell.SafetyState",
                {
                    "seq": int(safety["seq"][k]),
                    "zone": str(safety["zone"][k]),
                    "speed_scale": float(safety["speed_scale"][k]),
                    "stop": bool(safety["stop"][k]),
                    "min_distance": None if np.isnan(distance) else distance,
                    "separation_required": float(safety["separation_required"][k]),
                },
                t,
            )
    humans = load_arrays(run_dir / "humans.npz")
    if humans is not None:
        ends = np.cumsum(humans["count"])
        for k, t in enumerate(humans["t"]):
            pts = humans["points"][ends[k] - humans["count"][k] : ends[k]].astype("<f4")
            mcap.write(
                "/perception/humans",
                "sensor_msgs/msg/PointCloud2",
                {
                    "header": {"stamp": _stamp(t), "frame_id": "world"},
                    "height": 1,
                    "width": len(pts),
                    "fields": POINT_FIELDS,
                    "is_bigendian": False,
                    "point_step": 12,
                    "row_step": 12 * len(pts),
                    "data": pts.tobytes(),
                    "is_dense": True,
                },
                t,
            )
    for path in sorted(run_dir.glob("camera_*.npz")):
        name = path.stem[len("camera_") :]
        frames = load_arrays(path)
        for k, t in enumerate(frames["t"]):
            color, depth = frames["color"][k], frames["depth"][k].astype("<u2")
            h, w = depth.shape
            header = {"stamp": _stamp(t), "frame_id": f"camera_{name}"}
            mcap.write(
                f"/camera/{name}/color",
                "sensor_msgs/msg/Image",
                {
                    "header": header,
                    "height": h,
                    "width": w,
                    "encoding": "rgb8",
                    "is_bigendian": 0,
                    "step": 3 * w,
                    "data": np.ascontiguousarray(color, dtype=np.uint8).tobytes(),
                },
                t,
            )
            mcap.write(
                f"/camera/{name}/depth",
                "sensor_msgs/msg/Image",
                {"header": header, "height": h, "width": w, "encoding": "16UC1", "is_bigendian": 0, "step": 2 * w, "data": depth.tobytes()},
                t,
            )
    for e in events:
        mcap.write("/events", "drapecell.Event", e, float(e["t"]))


def export_rrd(run_dir: Path, out: Path) -> Path:
    """Write ``run_dir``'s record as rerun's ``.rrd`` (the picture ``drapecell view RUN_DIR`` shows)."""
    import rerun as rr

    from .view.replay import replay

    run_dir = check_run_dir(run_dir)
    tmp = out.with_name(f".{out.stem}.tmp.rrd")
    rec = rr.RecordingStream("drapecell", recording_id=run_dir.name)
    rec.save(str(tmp))
    replay(run_dir, rec)
    rec.flush()
    rec.disconnect()
    os.replace(tmp, out)
    return out
