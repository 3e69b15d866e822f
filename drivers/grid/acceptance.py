"""Whether the grid may execute a trajectory: the checks the wire protocol requires (docs/protocol.md), in order.

Returns a reason ('' when acceptable) instead of raising: a driver never crashes on input.
A GridTrajectory carries strokes only, so speed, acceleration and jerk are its finite
differences; the k-th difference quotient of a sampled smooth profile is a weighted average of
the k-th derivative, so it never exceeds a bound the profile itself keeps.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from drapecell.core.limits import (
    COMMAND_STALE_S,
    START_AT_HORIZON_S,
    GRID_START_TOLERANCE_M,
    GRID_START_VELOCITY_TOLERANCE_M_S,
)
from drapecell.core.messages import GridTrajectory

from drapecell.core.draping.grid_model import GridModel, stroke_problem

from ..protocol_parts import command_time_problem

LIMIT_SLACK = 1e-6  # relative, for round-off on limits a planner aimed at exactly


@dataclass
class Accepted:
    """A checked trajectory in the form the control loop follows (numpy, derivatives filled in)."""

    id: str
    dt: float
    stroke: np.ndarray  # K × N [m]
    velocity: np.ndarray  # K × N [m/s]
    acceleration: np.ndarray  # K × N [m/s²]
    suction: list[tuple[int, list[int], bool]]  # (sample, cups, on), in sample order
    start_at: float | None
    peak_velocity: np.ndarray  # N
    max_acceleration: np.ndarray
    max_jerk: np.ndarray

    @property
    def samples(self) -> int:
        return int(self.stroke.shape[0])

    @property
    def duration(self) -> float:
        return (self.samples - 1) * self.dt


def _derivatives(s: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and acceleration at every sample (central differences, one-sided at the ends)."""
    if s.shape[0] < 3:
        return np.zeros_like(s), np.zeros_like(s)
    v = np.gradient(s, dt, axis=0)
    a = np.gradient(v, dt, axis=0)
    v[0] = v[-1] = 0.0
    a[0] = a[-1] = 0.0
    return v, a


def check(
    message: GridTrajectory, model: GridModel, s_now: np.ndarray, ds_now: np.ndarray, now: float | None = None
) -> tuple[str, Accepted | None]:
    """('' and the trajectory) if the grid can run ``message`` from its present state, else (reason, None)."""
    now = time.time() if now is None else now
    stale = command_time_problem(message.t, now)  # too old, or from too far in the future
    if stale:
        return stale, None
    if (message.rows, message.cols) != (model.rows, model.cols):
        return f"rows × cols {message.rows} × {message.cols} do not match this grid's {model.rows} × {model.cols}", None
    if message.start_at is not None:
        ahead = message.start_at - now
        if not np.isfinite(message.start_at) or ahead > START_AT_HORIZON_S or ahead < -COMMAND_STALE_S:
            return f"start_at is {ahead:.2f} s from now (allowed: -{COMMAND_STALE_S:.1f} to {START_AT_HORIZON_S:.1f} s)", None
    if not (np.isfinite(message.dt) and message.dt > 0):
        return f"dt must be a positive number of seconds, got {message.dt}", None
    n = model.size
    mine = {"max_dq": model.max_speed_m_s, "max_ddq": model.max_acceleration_m_s2, "max_dddq": model.max_jerk_m_s3}
    stated = {}
    for field, limit in mine.items():
        values = np.asarray(getattr(message, field), dtype=float)
        if values.shape != (n,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
            return f"{field} must be {n} positive numbers (one per cup), got {len(getattr(message, field))} values", None
        over = np.flatnonzero(values > limit * (1 + LIMIT_SLACK))
        if over.size:
            i = int(over[0])
            return f"{field}[{i}] = {values[i]:.4g} exceeds this grid's actuator limit {limit:.4g}", None
        stated[field] = values
    try:
        s = np.asarray(message.stroke, dtype=float)
    except ValueError as exc:
        return f"stroke must be a rectangular K × {n} list ({exc})", None
    if s.ndim != 2 or s.shape[1] != n or s.shape[0] < 1:
        return f"stroke must be K × {n} samples (rows × cols, row-major), got shape {list(s.shape)}", None
    bad = np.argwhere(~np.isfinite(s))
    if bad.size:
        k, i = bad[0]
        return f"stroke[{k}][{i}] ({model.label(int(i))}) is not finite: {s[k, i]}", None
    dt = message.dt
    problem = stroke_problem(s, dt, model, stated["max_dq"], stated["max_ddq"], stated["max_dddq"], LIMIT_SLACK)
    if problem:
        return problem, None
    start_error = np.abs(s[0] - s_now)
    i = int(np.argmax(start_error))
    if start_error[i] > GRID_START_TOLERANCE_M:
        return (
            f"discontinuous with the grid: stroke[0] of {model.label(i)} is {s[0, i] * 1000:.1f} mm but the "
            f"actuator is at {s_now[i] * 1000:.1f} mm"
        ), None
    if np.max(np.abs(ds_now)) > GRID_START_VELOCITY_TOLERANCE_M_S:
        return "the grid is still moving; send trajectories from rest", None
    if s.shape[0] >= 2:
        first, last = np.abs(s[1] - s[0]) / dt, np.abs(s[-1] - s[-2]) / dt
        if np.max(first) > GRID_START_VELOCITY_TOLERANCE_M_S:
            return "does not start at rest (the first step moves)", None
        if np.max(last) > GRID_START_VELOCITY_TOLERANCE_M_S:
            return "does not end at rest (the last step moves)", None
    events = []
    for j, event in enumerate(message.suction):
        if event.at >= s.shape[0]:
            return f"suction[{j}] at sample {event.at}: the trajectory has only {s.shape[0]} samples", None
        cups = np.asarray(event.cups, dtype=int)
        if cups.size == 0 or np.any(cups < 0) or np.any(cups >= n):
            return f"suction[{j}]: cup indices must be 0..{n - 1}, got {event.cups}", None
        events.append((event.at, [int(c) for c in cups], event.on))
    events.sort(key=lambda e: e[0])
    v, a = _derivatives(s, dt)
    return "", Accepted(
        message.id,
        dt,
        s,
        v,
        a,
        events,
        message.start_at,
        np.max(np.abs(v), axis=0) if v.size else np.zeros(n),
        stated["max_ddq"],
        stated["max_dddq"],
    )
