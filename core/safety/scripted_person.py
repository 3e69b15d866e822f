"""A scripted person and the detector that sees them, for trying the safety chain in simulation.

It walks a recipe-given path at a set speed, starting a while after an arm first moves, stands
at the end, and walks back out; meanwhile it publishes ``Humans`` at a camera's 30 Hz as a
perfect detector would (sensor ``scripted``), with an empty list whenever nobody is in view —
a detector that says "nobody" is different from one that is silent.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from ..bus import Bus
from ..errors import MessageError
from ..messages import CobotState, Humans, Person, decode, humans_key

SENSOR = "scripted"
RATE_HZ = 30.0
RING_RADIUS_M = 0.2  # a person as a cylinder of this radius…
HEIGHTS_M = np.arange(0.1, 1.9, 0.2)  # …sampled at these heights


def body_points(xy: np.ndarray) -> np.ndarray:
    angles = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * RING_RADIUS_M
    return np.array([[xy[0] + dx, xy[1] + dy, z] for z in HEIGHTS_M for dx, dy in ring])


def position_at(path: np.ndarray, speed: float, dwell_s: float, leave: bool, t: float) -> np.ndarray | None:
    """Where the person is ``t`` seconds after they start walking; None once they have left."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_total = float(seg.sum())
    walk = s_total / speed
    if t <= walk:
        s = t * speed
    elif t <= walk + dwell_s or not leave:
        s = s_total
    elif t <= 2 * walk + dwell_s:
        s = s_total - (t - walk - dwell_s) * speed
    else:
        return None
    cumulative = np.concatenate([[0.0], np.cumsum(seg)])
    k = int(np.clip(np.searchsorted(cumulative, s, side="right") - 1, 0, len(seg) - 1))
    u = (s - cumulative[k]) / max(seg[k], 1e-12)
    return path[k] + u * (path[k + 1] - path[k])


def timeline(path: list[list[float]], speed_m_s: float, start_after_s: float, dwell_s: float, leave: bool) -> list[list[float]]:
    """The same walk as (t, x, y) rows — for a camera that renders the person instead."""
    points = np.asarray(path, dtype=float)[:, :2]
    rows, t = [], 0.0
    if start_after_s > 0:
        rows.append([0.0, *points[0]])
    t = start_after_s
    rows.append([t, *points[0]])
    for a, b in zip(points[:-1], points[1:]):
        t += float(np.linalg.norm(b - a)) / speed_m_s
        rows.append([t, *b])
    if leave:
        t += max(dwell_s, 1e-3)
        rows.append([t, *points[-1]])
        for a, b in zip(points[::-1][:-1], points[::-1][1:]):
            t += float(np.linalg.norm(b - a)) / speed_m_s
            rows.append([t, *b])
    return rows


def serve_scripted_person(
    bus: Bus, cell: str, path: list[list[float]], speed_m_s: float, start_after_s: float, dwell_s: float, leave: bool, stop: threading.Event
) -> None:
    waypoints = np.asarray(path, dtype=float)[:, :2]
    moving_since: list[float] = []

    def on_state(_key: str, payload: bytes) -> None:
        try:
            state = decode(CobotState, payload)
        except MessageError:
            return
        if state.mode == "running" and not moving_since:
            moving_since.append(time.monotonic())

    handle = bus.subscribe(f"drapecell/{cell}/cobot/*/state", on_state)
    publisher = bus.publisher(humans_key(cell))
    seq = 0
    try:
        while not stop.is_set():
            people = []
            if moving_since:
                t = time.monotonic() - moving_since[0] - start_after_s
                where = position_at(waypoints, speed_m_s, dwell_s, leave, t) if t >= 0 else None
                if where is not None:
                    people = [Person(id="scripted-1", points=body_points(where).tolist())]
            seq += 1
            publisher.put(Humans(seq=seq, people=people, sensor=SENSOR))
            stop.wait(1.0 / RATE_HZ)
    finally:
        handle.close()
        publisher.close()
