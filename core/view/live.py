"""The live view: the cell's streams from the bus, drawn as they arrive.

Arm states, the safety heartbeat, people and depth frames come from zenoh (any subscriber on the
cell's session may read them); the plans come from the run record when one is followed
(``--follow-record``: its event log is read as it grows and each step's planned paths are drawn
once the step is ready, each step's coverage once it is judged, and a grid tool's geometry).
Every callback takes one lock, so the picture's state stays consistent
across zenoh's threads. Streams are drawn in batches of BATCH_S: the picture lags the cell by that
much, and the viewer costs a few ms of CPU per batch instead of per message.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from ..bus import Bus
from ..errors import MessageError
from ..messages import CobotState, GridState, Humans, SafetyState, decode, decode_rgbd, humans_key, key, safety_state_key
from .replay import log_record_event, read_events, ssm_overrides
from .scene import CellPicture, grid_from_record, mould_from_record, reduced_margin

CAMERA_PERIOD_S = 0.5  # depth clouds drawn at most this often per camera [s]: a cloud is ~20 k points
BATCH_S = 0.1  # arm states and heartbeats are drawn in batches this long [s] (one call per link, not per message)
RECORD_POLL_S = 0.25  # how often a followed record's event log is read for new lines [s]
DRAIN_QUIET_S = 0.5  # a view beside a run, told to close, draws on until its streams were quiet this long [s] ...
DRAIN_MAX_S = 5.0  # ... or this long at most (the run kills a viewer that has not ended 8 s after it was told)


class LiveView:
    """Subscribes to one cell and logs into ``rec``; ``close()`` unsubscribes and finishes the picture."""

    def __init__(self, bus: Bus, cell: str, rec, robot: str = "ur10", follow_record: Path | None = None) -> None:
        from ..robot import load_robot

        self.bus, self.cell, self.rec = bus, cell, rec
        self.follow_record = Path(follow_record) if follow_record is not None else None
        overrides = ssm_overrides(self.follow_record) if self.follow_record is not None else {}
        self.picture = CellPicture(rec, robot=robot, reduced_margin_m=reduced_margin(overrides))
        self._kinematics = load_robot(robot)
        self._lock = threading.Lock()
        self._camera_t: dict[str, float] = {}
        self._states: dict[str, list[CobotState]] = {}  # per arm, the states not yet drawn
        self._safety: list[SafetyState] = []
        self.lags_s: list[float] = []  # per arm state: its age [s] (sender clock to now) when it was drawn
        self.counts = {"state": 0, "safety": 0, "people": 0, "camera": 0, "event": 0, "grid": 0}
        self._latest_q: np.ndarray | None = None  # the newest arm state's joints: a grid is posed by them
        self._grids: dict[str, list[tuple]] = {}  # per grid, (state, flange pose) not yet drawn
        # the grid tool's geometry: the record's tool.json is written before a run starts its viewer
        self._grid = grid_from_record(self.follow_record) if self.follow_record is not None else None
        self._stop = threading.Event()
        self._last_message = time.monotonic()  # when a stream's message last arrived (for the drain on close)
        self._handles = [
            bus.subscribe(f"{key(cell, 'cobot')}/*/state", self._on_state),
            bus.subscribe(safety_state_key(cell), self._on_safety),
            bus.subscribe(humans_key(cell), self._on_humans),
            bus.subscribe(f"{key(cell, 'camera')}/*/rgbd", self._on_frame),
            bus.subscribe(f"{key(cell, 'grid')}/*/state", self._on_grid),
        ]
        self._follower = None
        if self.follow_record is not None:
            self._follower = threading.Thread(target=self._follow, name="view-record", daemon=True)
            self._follower.start()

    def _on_state(self, key_expr: str, payload: bytes) -> None:
        self._last_message = time.monotonic()
        try:
            state = decode(CobotState, payload)
        except MessageError:
            return
        device = key_expr.split("/")[-2]
        with self._lock:
            batch = self._states.setdefault(device, [])
            batch.append(state)
            self._latest_q = np.asarray(state.q, dtype=float)
            self.counts["state"] += 1
            if state.t - batch[0].t >= BATCH_S:
                self._flush_states(device)

    def _flush_states(self, device: str) -> None:
        batch, self._states[device] = self._states.get(device, []), []
        if batch:
            self.picture.log_states(device, [s.t for s in batch], [s.q for s in batch], [s.tcp for s in batch])
            now = time.time()
            self.lags_s += [now - s.t for s in batch]

    def _on_safety(self, _key: str, payload: bytes) -> None:
        self._last_message = time.monotonic()
        try:
            s = decode(SafetyState, payload)
        except MessageError:
            return
        with self._lock:
            self._safety.append(s)
            self.counts["safety"] += 1
            if s.t - self._safety[0].t >= BATCH_S:
                self._flush_safety()

    def _flush_safety(self) -> None:
        batch, self._safety = self._safety, []
        if batch:
            self.picture.log_safety(
                [s.t for s in batch],
                [s.zone for s in batch],
                [s.speed_scale for s in batch],
                [s.min_distance for s in batch],
                [s.separation_required for s in batch],
                [s.reason for s in batch],
                device=next(iter(self._states), "arm"),
            )

    def _on_humans(self, _key: str, payload: bytes) -> None:
        self._last_message = time.monotonic()
        try:
            humans = decode(Humans, payload)
        except MessageError:
            return
        points = [pt for p in humans.people for pt in p.points]
        ids = [p.id for p in humans.people for _ in p.points]
        with self._lock:
            self.picture.log_people(humans.t, humans.sensor, points, ids)
            self.counts["people"] += 1

    def _on_grid(self, key_expr: str, payload: bytes) -> None:
        """A grid tool's state, drawn on the arm's newest pose; the tool's geometry comes from the
        followed record (without one, the grid is counted but not drawn)."""
        self._last_message = time.monotonic()
        try:
            state = decode(GridState, payload)
        except MessageError:
            return
        name = key_expr.split("/")[-2]
        with self._lock:
            self.counts["grid"] += 1
            if self._grid is None or self._latest_q is None or len(state.stroke) != len(self._grid.cups_tcp):
                return
            batch = self._grids.setdefault(name, [])
            batch.append((state, self._latest_q))
            if state.t - batch[0][0].t >= BATCH_S:
                self._flush_grid(name)

    def _flush_grid(self, name: str) -> None:
        batch, self._grids[name] = self._grids.get(name, []), []
        if batch:
            poses = np.array([self._kinematics.fk(q) for _, q in batch])
            states = [s for s, _ in batch]
            self.picture.log_grid(name, self._grid, [s.t for s in states], poses, [s.stroke for s in states], [s.suction for s in states])

    def _on_frame(self, key_expr: str, payload: bytes) -> None:
        self._last_message = time.monotonic()
        name = key_expr.split("/")[-2]
        now = time.monotonic()
        if now - self._camera_t.get(name, -1e9) < CAMERA_PERIOD_S:
            return
        self._camera_t[name] = now
        try:
            header, color, depth = decode_rgbd(payload)
        except MessageError:
            return
        i = header.intrinsics
        with self._lock:
            self.picture.log_depth_cloud(header.t, name, color, depth, header.depth_scale, (i.fx, i.fy, i.cx, i.cy), header.T_world_camera)
            self.counts["camera"] += 1

    def _follow(self) -> None:
        """Read the followed record's event log as it grows (plans, steps, outcome) until closed."""
        with self._lock:
            mould = mould_from_record(self.follow_record)
            if mould is not None:
                self.picture.log_mould(*mould)
        seen = 0
        while True:
            closing = self._stop.wait(RECORD_POLL_S)
            try:
                events = read_events(self.follow_record)
            except OSError:
                events = []
            with self._lock:
                for event in events[seen:]:
                    log_record_event(self.picture, self.follow_record, event, self._kinematics)
                    self.counts["event"] += 1
            seen = max(seen, len(events))
            if closing:
                return

    def lag_summary(self) -> str:
        if not self.lags_s:
            return "no states drawn"
        lags = np.asarray(self.lags_s) * 1000.0
        return f"states drawn {np.median(lags):.1f} ms (median) and {np.percentile(lags, 99):.1f} ms (p99) after they were sent"

    def _drain(self) -> None:
        """Beside a run (a followed record), the run stops its drivers before its viewer: what they
        sent before they stopped may still be queued here behind a busy CPU. Draw it before closing."""
        if self.follow_record is None:
            return
        start = time.monotonic()
        while time.monotonic() - self._last_message < DRAIN_QUIET_S and time.monotonic() - start < DRAIN_MAX_S:
            time.sleep(0.05)

    def close(self) -> None:
        self._drain()
        for handle in self._handles:
            handle.close()
        self._stop.set()
        if self._follower is not None:
            self._follower.join(timeout=5.0)
        with self._lock:
            for device in list(self._states):
                self._flush_states(device)
            self._flush_safety()
            for name in list(self._grids):
                self._flush_grid(name)
            self.picture.finish()
