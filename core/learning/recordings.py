"""Real RealSense recordings into the point-cloud dataset, beside the simulator's.

A recording is played back (``perception.realsense``), each frame goes through the same
preprocessing as a rendered one (align, deproject, crop to the mould's box, clean, voxel-thin,
FPS to M points) and is appended as one ``recordings/<id>`` group in the layout
``dataset.build_dataset`` writes, so ``load_recordings``, training and evaluation read it
unchanged. What a real recording cannot know is stored as absent, never guessed:

    points                  T × M × 6   XYZ [m, mould frame] + RGB 0..1, as for the sim
    label                   T × M       255 everywhere: no per-point truth (the sim writes 0 / 1)
    T_world_flange, _tcp    T × 4 × 4   NaN: no ground-truth tool motion
    aruco_T_world_flange    T × 4 × 4   the tool's marker estimate where a known marker is seen, else NaN
    t                       T           [s] since the first frame (device clock)
    T_world_camera          4 × 4       the depth camera in the mould frame, as given
    attrs: mould, tool (marker vote, "" if none seen), tool_truth (the tool the operator names),
           face, feature, feature_kind ("" unless given), split, source = "realsense",
           ground_truth = False, recording, device, unpaired_frames

The camera's pose in the mould frame is the user's to give: nothing in a recording says where
the mould was.
"""

from __future__ import annotations

import json
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import DrapecellError
from ..perception.aruco import detect_tools
from ..perception.cloud import Box, sample_cloud
from ..perception.realsense import open_recording
from .dataset import SPLIT_RULE, mould_cad_cloud

LABEL_UNKNOWN = 255
SPLITS = ("train", "val", "test", "heldout")


@dataclass
class ImportReport:
    dataset: str
    id: str
    frames: int
    points: int  # M
    unpaired_frames: int  # depth or colour frames without a partner, left out
    marker_seen: float  # share of frames with the named tool's marker detected
    tool_from_marker: str  # the marker vote ("" if no known marker was seen)
    cloud_points_median: int  # points per frame inside the mould's box, before sampling
    seconds: float


def parse_pose(text: str) -> np.ndarray:
    """``"x,y,z,roll,pitch,yaw"`` [m, deg; fixed axes x, y, z] → 4 × 4 pose."""
    from ..robot import pose_from_xyz_rpy
    from ..units import deg_to_rad

    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6 or not np.all(np.isfinite(v)):
        raise DrapecellError(f"pose {text!r}: expected six comma-separated numbers x,y,z [m],roll,pitch,yaw [deg]")
    return pose_from_xyz_rpy(v[:3], list(deg_to_rad(v[3:])))


def _existing(dataset: Path, mould: str, rid: str) -> tuple[int | None, Box | None]:
    """(M, the mould's crop box) of an existing dataset file; (None, None) for a new one."""
    import h5py

    if not dataset.exists():
        return None, None
    try:
        f = h5py.File(dataset, "r")
    except OSError as exc:
        raise DrapecellError(f"--dataset {dataset}: not an HDF5 file ({exc})") from exc
    with f:
        if f"recordings/{rid}" in f:
            raise DrapecellError(f"{dataset}: recording {rid!r} exists already; give another --id")
        m = int(f.attrs["points"]) if "points" in f.attrs else None
        if f"moulds/{mould}/box" not in f:
            return m, None
        lo, hi = f[f"moulds/{mould}/box"][()]
        return m, Box(tuple(lo.tolist()), tuple(hi.tolist()))


def _example_mould(mould: str):
    from .demos import MOULDS_DIR, load_mould

    known = sorted(p.stem for p in MOULDS_DIR.glob("*.ply"))
    if mould not in known:
        raise DrapecellError(f"--mould {mould!r}: not in the dataset and not an example mould; known: {', '.join(known)}")
    return load_mould(mould)


def import_recording(
    recording: str | Path,
    dataset: str | Path,
    *,
    mould: str,
    tool: str,
    T_world_camera: np.ndarray,
    split: str = "train",
    points: int | None = None,
    recording_id: str | None = None,
    feature_kind: str = "",
    voxel_m: float = 0.008,
    seed: int = 0,
    progress: Callable[[int, str], None] = lambda done, what: None,
) -> ImportReport:
    """Append a RealSense recording to ``dataset`` (created if missing) as one recording group.

    ``T_world_camera``: the depth camera's pose in the mould frame. ``points`` (M) defaults to
    the file's, or 512 for a new file; an M other than the file's is an error. Everything is
    checked and every frame processed before the file is opened for writing, so a bad recording
    leaves the dataset as it was. An example mould new to the file gets its CAD cloud and box.
    """
    import time

    import h5py

    from .demos import default_tools

    started = time.perf_counter()
    recording, dataset = Path(recording), Path(dataset)
    tools = default_tools()
    if tool not in tools:
        raise DrapecellError(f"--tool {tool!r}: unknown; known: {', '.join(sorted(tools))}")
    if split not in SPLITS:
        raise DrapecellError(f"--split {split!r}: must be one of {', '.join(SPLITS)}")
    T_world_camera = np.asarray(T_world_camera, dtype=float)
    rid = recording_id or f"real_{recording.stem}"
    file_points, box = _existing(dataset, mould, rid)
    if points is not None and file_points is not None and points != file_points:
        raise DrapecellError(f"--points {points}: {dataset} holds clouds of {file_points} points")
    points = file_points or points or 512
    mesh = None
    if box is None:
        mesh = _example_mould(mould)
        box = Box.around(mesh.vertices)
    by_marker = {t.marker_id: t for t in tools.values()}
    rng = np.random.default_rng(seed)
    clouds, aruco, t, sizes = [], [], [], []
    votes: Counter[str] = Counter()
    rec = open_recording(recording)  # a bad file fails here, before the dataset is written
    T_world_color = T_world_camera @ rec.info.T_depth_color
    color_intr = rec.info.color.intrinsics
    with rec:
        for frame in rec.frames():
            cloud = rec.cloud(frame, T_world_camera, box)
            if len(cloud) == 0:
                raise DrapecellError(
                    f"{recording}: frame {frame.index} has no depth inside mould {mould!r}'s box; "
                    "check --camera-pose (the depth camera in the mould frame)"
                )
            sizes.append(len(cloud))
            clouds.append(sample_cloud(cloud, points, voxel_m, rng)[0])
            T_marker = np.full((4, 4), np.nan)
            for marker in detect_tools(frame.color, color_intr, T_world_color, by_marker):
                if marker.tool is not None:
                    votes[marker.tool] += 1
                    if marker.tool == tool:
                        T_marker = marker.T_world_flange
            aruco.append(T_marker)
            t.append(frame.t_s)
            progress(frame.index + 1, f"frame {frame.index + 1}")
    if not clouds:
        raise DrapecellError(f"{recording}: no frame with both depth and colour")
    n = len(clouds)
    vote = votes.most_common(1)[0][0] if votes else ""
    with h5py.File(dataset, "a") as f:
        if "points" not in f.attrs:  # a new file: the build's attributes, with no simulated moulds
            f.attrs.update(
                points=points,
                fps=rec.info.depth.fps,
                split_rule=SPLIT_RULE,
                config=json.dumps({"source": "realsense import", "points": points, "voxel_m": voxel_m}),
                train_moulds=json.dumps([]),
                test_mould="",
            )
        if mesh is not None:
            mg = f.require_group(f"moulds/{mould}")
            mg["cad"] = mould_cad_cloud(mesh, points)
            mg["box"] = np.array([box.lo, box.hi])
        g = f.create_group(f"recordings/{rid}")
        g.create_dataset("points", data=np.stack(clouds), compression="gzip", compression_opts=4)
        g.create_dataset("label", data=np.full((n, points), LABEL_UNKNOWN, np.uint8), compression="gzip")
        g["T_world_flange"] = np.full((n, 4, 4), np.nan)
        g["T_world_tcp"] = np.full((n, 4, 4), np.nan)
        g["aruco_T_world_flange"] = np.stack(aruco)
        g["t"] = np.asarray(t)
        g["T_world_camera"] = T_world_camera
        g.attrs.update(
            mould=mould,
            tool=vote,
            tool_truth=tool,
            face="",
            feature="",
            feature_kind=feature_kind,
            split=split,
            source="realsense",
            ground_truth=False,
            recording=str(recording),
            device=rec.info.device,
            unpaired_frames=rec.unpaired,
        )
    seen = float(np.mean([np.isfinite(a[0, 0]) for a in aruco]))
    return ImportReport(str(dataset), rid, n, points, rec.unpaired, seen, vote, int(np.median(sizes)), time.perf_counter() - started)
