"""Run records: ``runs/<id>/`` with the recipe and its hash, plugin versions, the event log,
planned and executed trajectories (with joint names; the executed ones with the TCP pose), a grid
tool's strokes and suction, each contact step's coverage per feature sample, the people the
detectors reported, camera frames at a chosen rate, and plots.

The event log is appended and flushed line by line so a crash leaves a readable log; every
other file is written to a temporary name and renamed, so none is ever half-written.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from .messages import CobotState, GridState, Humans, RgbdFrame
from .npz import savez_fast


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


class RunRecord:
    def __init__(self, root: Path, recipe_name: str) -> None:
        stamp = datetime.now(timezone.utc).strftime("%Y%m%d-%H%M%S")
        slug = re.sub(r"[^A-Za-z0-9_.-]+", "-", recipe_name).strip("-")[:40] or "run"
        self.id = f"{stamp}-{slug}-{secrets.token_hex(2)}"
        self.dir = Path(root) / self.id
        self.dir.mkdir(parents=True, exist_ok=False)
        self._events = open(self.dir / "events.jsonl", "a", encoding="utf-8", buffering=1)
        self._lock = threading.Lock()
        self._states: dict[str, list[tuple]] = {}

    def event(self, name: str, /, **fields: Any) -> None:
        line = json.dumps({"t": time.time(), "event": name, **fields}, default=str)
        with self._lock:
            if not self._events.closed:
                self._events.write(line + "\n")
                self._events.flush()

    def write_text(self, name: str, text: str) -> Path:
        path = self.dir / name
        _atomic_write(path, text.encode())
        return path

    def write_json(self, name: str, obj: Any) -> Path:
        return self.write_text(name, json.dumps(obj, indent=2, default=str) + "\n")

    def save_arrays(self, name: str, **arrays: np.ndarray) -> Path:
        path = self.dir / name
        tmp = path.with_name(f".{path.stem}.tmp.npz")
        savez_fast(tmp, arrays)
        os.replace(tmp, path)
        return path

    def save_coverage(self, index: int, coverages: dict) -> Path | None:
        """Step ``index``'s coverage as judged from the executed motion, per feature ``k``:
        ``feature{k}`` (its id), ``points{k}`` (its samples, N × 3 [m] in base), ``covered{k}``
        (N bool) and ``fraction{k}`` (the weighted share covered); None when there is none."""
        if not coverages:
            return None
        arrays: dict[str, np.ndarray] = {}
        for k, (fid, cov) in enumerate(coverages.items()):
            arrays[f"feature{k}"] = np.array(str(fid))
            arrays[f"points{k}"] = np.asarray(cov.samples.points, dtype=float).reshape(-1, 3)
            arrays[f"covered{k}"] = np.asarray(cov.covered, dtype=bool)
            arrays[f"fraction{k}"] = np.array(float(cov.fraction))
        return self.save_arrays(f"coverage_step{index}.npz", **arrays)

    # --- the executed motion, from the drivers' state streams ------------------------------
    def state_listener(self, device: str):
        samples = self._states.setdefault(device, [])

        def listen(state: CobotState) -> None:
            samples.append(
                (
                    state.t,
                    state.seq,
                    state.q,
                    state.dq,
                    state.mode,
                    state.speed_scale,
                    state.trajectory_id or "",
                    state.tcp,
                    state.joint_names,
                )
            )

        return listen

    def humans_listener(self):
        """People as the detectors reported them (``perception/humans``), for replay and export."""
        samples = self._states.setdefault("__humans__", [])

        def listen(humans: Humans) -> None:
            samples.append((humans.t, humans.seq, humans.sensor, [(p.id, p.points) for p in humans.people]))

        return listen

    def humans(self) -> dict[str, np.ndarray] | None:
        """One row per message (``t``, ``seq``, ``sensor``, ``count`` of points) and the points of all
        messages one after another (``points`` N × 3 [m] in world, ``person`` the id of each point's person)."""
        samples = sorted(self._states.get("__humans__", []), key=lambda s: s[0])
        if not samples:
            return None
        points = [pt for s in samples for _, pts in s[3] for pt in pts]
        return {
            "t": np.array([s[0] for s in samples]),
            "seq": np.array([s[1] for s in samples]),
            "sensor": np.array([s[2] for s in samples]),
            "count": np.array([sum(len(pts) for _, pts in s[3]) for s in samples], dtype=np.int64),
            "points": np.array(points, dtype=float).reshape(-1, 3),
            "person": np.array([pid for s in samples for pid, pts in s[3] for _ in pts], dtype=str),
        }

    def grid_listener(self, name: str):
        """Grid tool ``name``'s state stream (strokes and suction per cup), for replay and export."""
        samples = self._states.setdefault(f"__grid__{name}", [])

        def listen(state: GridState) -> None:
            samples.append((state.t, state.seq, state.stroke, state.suction, state.mode, state.trajectory_id or ""))

        return listen

    def grid(self, name: str) -> dict[str, np.ndarray] | None:
        """One row per state message: ``t``, ``seq``, ``stroke`` (N × cups [m], row-major),
        ``suction`` (N × cups), ``mode``, ``trajectory_id``."""
        samples = sorted(self._states.get(f"__grid__{name}", []), key=lambda s: s[1])
        if not samples:
            return None
        width = len(samples[0][2])
        samples = [s for s in samples if len(s[2]) == width == len(s[3])]
        return {
            "t": np.array([s[0] for s in samples]),
            "seq": np.array([s[1] for s in samples]),
            "stroke": np.array([s[2] for s in samples], dtype=float).reshape(len(samples), width),
            "suction": np.array([s[3] for s in samples], dtype=bool).reshape(len(samples), width),
            "mode": np.array([s[4] for s in samples]),
            "trajectory_id": np.array([s[5] for s in samples]),
        }

    def camera_listener(self, name: str, period_s: float):
        """Frames of camera ``name`` kept at most once per ``period_s`` (sender clock): a run record
        keeps what the camera saw without keeping every frame."""
        frames = self._states.setdefault(f"__camera__{name}", [])
        last = {"t": -np.inf}

        def listen(header: RgbdFrame, color: np.ndarray, depth: np.ndarray) -> None:
            if header.t - last["t"] < period_s:
                return
            last["t"] = header.t
            frames.append((header, np.array(color), np.array(depth)))

        return listen

    def camera_frames(self, name: str) -> dict[str, np.ndarray] | None:
        frames = list(self._states.get(f"__camera__{name}", []))
        if not frames:
            return None
        h0 = frames[0][0]
        frames = [f for f in frames if (f[0].width, f[0].height) == (h0.width, h0.height)]
        return {
            "t": np.array([f[0].t for f in frames]),
            "seq": np.array([f[0].seq for f in frames]),
            "color": np.stack([f[1] for f in frames]),
            "depth": np.stack([f[2] for f in frames]),
            "depth_scale": np.array([f[0].depth_scale for f in frames]),
            "intrinsics": np.array([[f[0].intrinsics.fx, f[0].intrinsics.fy, f[0].intrinsics.cx, f[0].intrinsics.cy] for f in frames]),
            "T_world_camera": np.array([f[0].T_world_camera for f in frames], dtype=float),
        }

    def safety_listener(self):
        samples = self._states.setdefault("__safety__", [])

        def listen(state) -> None:
            samples.append(
                (
                    state.t,
                    state.seq,
                    state.zone,
                    state.speed_scale,
                    state.stop,
                    np.nan if state.min_distance is None else state.min_distance,
                    state.separation_required,
                )
            )

        return listen

    def safety(self) -> dict[str, np.ndarray] | None:
        samples = sorted(self._states.get("__safety__", []), key=lambda s: s[0])
        if not samples:
            return None
        columns = list(zip(*samples))
        return {
            "t": np.array(columns[0]),
            "seq": np.array(columns[1]),
            "zone": np.array(columns[2]),
            "speed_scale": np.array(columns[3]),
            "stop": np.array(columns[4]),
            "min_distance": np.array(columns[5], dtype=float),
            "separation_required": np.array(columns[6]),
        }

    def executed(self, device: str) -> dict[str, np.ndarray] | None:
        samples = list(self._states.get(device, []))
        if len(samples) < 2:
            return None
        samples.sort(key=lambda s: s[1])
        return {
            "t": np.array([s[0] for s in samples]),
            "seq": np.array([s[1] for s in samples]),
            "q": np.array([s[2] for s in samples]),
            "dq": np.array([s[3] for s in samples]),
            "mode": np.array([s[4] for s in samples]),
            "speed_scale": np.array([s[5] for s in samples]),
            "trajectory_id": np.array([s[6] for s in samples]),
            "tcp": np.array([s[7] for s in samples], dtype=float),  # [x, y, z, qx, qy, qz, qw] in base [m]
            "joint_names": np.array(samples[-1][8], dtype=str),
        }

    def close(self) -> None:
        with self._lock:
            self._events.close()
