"""One validation for every trajectory, planned or recorded: limits, continuity, TCP speed.

`drapecell plan`, the drivers (before accepting a command) and the tests all call
:func:`validate_trajectory`, so "valid" means one thing. Each check reports its worst sample,
so a failure says where and by how much, not just that.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..limits import SAMPLE_CONSISTENCY_TOLERANCE, JointLimits
from .trajectory import Trajectory

LIMIT_SLACK = 1e-6  # relative slack for round-off on limits that a planner aimed at exactly


@dataclass(frozen=True)
class Check:
    """The result of one check with its worst sample (``sample`` and ``joint`` where they apply)."""

    name: str
    ok: bool
    worst: float
    limit: float
    unit: str
    sample: int | None = None
    joint: str | None = None

    def text(self) -> str:
        where = []
        if self.sample is not None:
            where.append(f"sample {self.sample}")
        if self.joint is not None:
            where.append(self.joint)
        place = f" at {', '.join(where)}" if where else ""
        verdict = "ok" if self.ok else "exceeds"
        return f"{self.name}: worst {self.worst:.6g} {self.unit}{place} ({verdict} limit {self.limit:.6g} {self.unit})"


@dataclass
class ValidationReport:
    checks: list[Check] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks)

    @property
    def failures(self) -> list[Check]:
        return [c for c in self.checks if not c.ok]

    def first_failure(self) -> str:
        return self.failures[0].text() if self.failures else ""

    def as_dict(self) -> dict:
        return {"ok": self.ok, "checks": [asdict(c) for c in self.checks]}


def _worst(values: np.ndarray, bound: np.ndarray, names: tuple[str, ...], name: str, unit: str, offset: int = 0) -> Check:
    """Worst |value| relative to its per-joint bound; reports the absolute worst value."""
    if values.size == 0:
        return Check(name, True, 0.0, float(np.max(bound)) if np.size(bound) else 0.0, unit)
    ratio = np.abs(values) / np.maximum(bound, 1e-300)
    i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    ok = bool(ratio[i, j] <= 1.0 + LIMIT_SLACK)
    return Check(name, ok, float(abs(values[i, j])), float(bound[j]), unit, int(i) + offset, names[j])


def structure_problem(traj: Trajectory) -> str:
    """Shape, finiteness and period problems that make every other check meaningless ('' if none)."""
    dof = len(traj.joint_names)
    if not (np.isfinite(traj.dt) and traj.dt > 0):
        return f"dt must be a positive number of seconds, got {traj.dt}"
    for label in ("q", "dq", "ddq"):
        arr = getattr(traj, label)
        if arr.ndim != 2 or arr.shape[1] != dof or arr.shape[0] < 1:
            return f"{label} must be K × {dof} samples, got shape {list(arr.shape)}"
    if not (traj.q.shape == traj.dq.shape == traj.ddq.shape):
        return f"q, dq and ddq differ in shape: {list(traj.q.shape)}, {list(traj.dq.shape)}, {list(traj.ddq.shape)}"
    for label in ("q", "dq", "ddq"):
        arr = getattr(traj, label)
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            i, j = bad[0]
            return f"{label}[{i}][{j}] ({traj.joint_names[j]}) is not finite: {arr[i, j]}"
    return ""


def validate_trajectory(
    traj: Trajectory,
    limits: JointLimits,
    *,
    robot=None,
    tcp_speed_limit: float | None = None,
) -> ValidationReport:
    """Check ``traj`` against ``limits`` (and the TCP speed cap when a robot model is given).

    Assumes :func:`structure_problem` returned ''. Jerk is the finite difference of ``ddq``;
    continuity compares each step of ``q`` (and ``dq``) with what the sampled derivatives imply,
    which is what catches a jump between two samples.
    """
    names = tuple(traj.joint_names)
    report = ValidationReport()
    q, dq, ddq, dt = traj.q, traj.dq, traj.ddq, traj.dt

    below = limits.lower - q
    above = q - limits.upper
    excess = np.maximum(below, above)
    i, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    report.checks.append(
        Check("joint position", bool(excess[i, j] <= 1e-9), float(q[i, j]),
              float(limits.upper[j] if above[i, j] >= below[i, j] else limits.lower[j]), "rad", int(i), names[j])
    )
    report.checks.append(_worst(dq, limits.max_velocity, names, "joint velocity", "rad/s"))
    report.checks.append(_worst(ddq, limits.max_acceleration, names, "joint acceleration", "rad/s^2"))
    report.checks.append(_worst(np.diff(ddq, axis=0) / dt, limits.max_jerk, names, "joint jerk", "rad/s^3"))

    # continuity: q steps against the Taylor step implied by dq and ddq (exact for piecewise-constant jerk)
    if traj.samples > 1:
        predicted = dq[:-1] * dt + (2.0 * ddq[:-1] + ddq[1:]) * dt * dt / 6.0
        step_error = np.diff(q, axis=0) - predicted
        tolerance = np.maximum(SAMPLE_CONSISTENCY_TOLERANCE * limits.max_velocity * dt, 1e-7)
        report.checks.append(_worst(step_error, tolerance, names, "position continuity", "rad", offset=1))
        velocity_error = np.diff(dq, axis=0) - 0.5 * (ddq[:-1] + ddq[1:]) * dt
        tolerance = np.maximum(SAMPLE_CONSISTENCY_TOLERANCE * limits.max_acceleration * dt, 1e-7)
        report.checks.append(_worst(velocity_error, tolerance, names, "velocity continuity", "rad/s", offset=1))

    if robot is not None and tcp_speed_limit is not None and traj.samples > 1:
        positions = np.array([robot.fk(row)[:3, 3] for row in q])
        speed = np.linalg.norm(np.diff(positions, axis=0), axis=1) / dt
        k = int(np.argmax(speed))
        report.checks.append(
            Check("TCP speed", bool(speed[k] <= tcp_speed_limit * (1 + 1e-3)), float(speed[k]),
                  float(tcp_speed_limit), "m/s", k + 1)
        )
    return report
