"""One validation for every trajectory, planned or recorded: limits, continuity, TCP speed, path.

`drapecell plan`, the drivers (before accepting a command) and the tests all call
:func:`validate_trajectory`, so "valid" means one thing. Each check reports its worst sample,
so a failure says where and by how much, not just that.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..limits import (
    PATH_DEVIATION_TOLERANCE_M,
    PATH_ORIENTATION_TOLERANCE_RAD,
    SAMPLE_CONSISTENCY_TOLERANCE,
    JointLimits,
)
from .deviation import path_deviation
from .kinematics import BatchKinematics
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
    tcp_speed_limit: float | np.ndarray | None = None,
    reference_path: np.ndarray | None = None,
    path_tolerance: float = PATH_DEVIATION_TOLERANCE_M,
    orientation_tolerance: float = PATH_ORIENTATION_TOLERANCE_RAD,
    reference_samples: slice | None = None,
) -> ValidationReport:
    """Check ``traj`` against ``limits``; with a robot model also TCP speed and path deviation.

    Assumes :func:`structure_problem` returned ''. Jerk is the finite difference of ``ddq``;
    continuity compares each step of ``q`` (and ``dq``) with what the sampled derivatives imply,
    which is what catches a jump between two samples.

    Args:
        robot: the arm model (with its tool's ``T_flange_tcp``); needed for the TCP checks.
        tcp_speed_limit: TCP speed cap [m/s], one number or one per sample (a step between two
            samples is held to the larger of its two ends' caps).
        reference_path: the geometric path the TCP should follow, in the robot's ``base`` frame:
            M × 3 positions, or M × 4 × 4 poses to check orientation too.
        path_tolerance: largest allowed distance from the reference path [m].
        orientation_tolerance: largest allowed angle from the reference orientation [rad].
        reference_samples: the samples that should follow the reference (default: all), e.g. the
            stroke inside a trajectory that starts with a free move.
    """
    names = tuple(traj.joint_names)
    report = ValidationReport()
    q, dq, ddq, dt = traj.q, traj.dq, traj.ddq, traj.dt

    below = limits.lower - q
    above = q - limits.upper
    excess = np.maximum(below, above)
    i, j = np.unravel_index(int(np.argmax(excess)), excess.shape)
    report.checks.append(
        Check(
            "joint position",
            bool(excess[i, j] <= 1e-9),
            float(q[i, j]),
            float(limits.upper[j] if above[i, j] >= below[i, j] else limits.lower[j]),
            "rad",
            int(i),
            names[j],
        )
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

    if robot is None:
        return report
    need_tcp = (tcp_speed_limit is not None and traj.samples > 1) or reference_path is not None
    if need_tcp:
        poses = _tcp_poses(robot, q)
    if tcp_speed_limit is not None and traj.samples > 1:
        speed = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1) / dt
        cap = np.broadcast_to(np.asarray(tcp_speed_limit, dtype=float), (traj.samples,))
        cap = np.maximum(cap[:-1], cap[1:])
        k = int(np.argmax(speed / cap))
        report.checks.append(Check("TCP speed", bool(speed[k] <= cap[k] * (1 + 1e-3)), float(speed[k]), float(cap[k]), "m/s", k + 1))
    if reference_path is not None:
        report.checks.extend(
            _deviation_checks(poses, np.asarray(reference_path, dtype=float), path_tolerance, orientation_tolerance, reference_samples)
        )
    return report


def _tcp_poses(robot, q: np.ndarray) -> np.ndarray:
    """TCP poses of every sample: batched for serial revolute arms, else one FK per sample."""
    try:
        return BatchKinematics(robot).tcp_poses(q)
    except (ValueError, AttributeError):
        return np.array([robot.fk(row) for row in q])


def _deviation_checks(poses, reference, tolerance, angle_tolerance, samples) -> list[Check]:
    selected = np.arange(len(poses))[samples if samples is not None else slice(None)]
    if selected.size == 0:
        return []
    with_rotations = reference.ndim == 3
    ref_positions = reference[:, :3, 3] if with_rotations else reference
    dev = path_deviation(
        poses[selected, :3, 3],
        ref_positions,
        rotations=poses[selected, :3, :3] if with_rotations else None,
        reference_rotations=reference[:, :3, :3] if with_rotations else None,
    )
    k = int(np.argmax(dev.distance))
    checks = [Check("path deviation", bool(dev.distance[k] <= tolerance), float(dev.distance[k]), float(tolerance), "m", int(selected[k]))]
    if dev.angle is not None:
        k = int(np.argmax(dev.angle))
        checks.append(
            Check(
                "path orientation",
                bool(dev.angle[k] <= angle_tolerance),
                float(dev.angle[k]),
                float(angle_tolerance),
                "rad",
                int(selected[k]),
            )
        )
    return checks
