"""Whether the arm may execute a trajectory: the checks the wire protocol requires (docs/protocol.md), in order.

Returns a reason string ('' when acceptable) instead of raising: a driver never crashes on
input, and the sender learns exactly which field, sample and joint was wrong.
"""

from __future__ import annotations

import time

import numpy as np

from drapecell.core.limits import (
    COMMAND_STALE_S,
    START_AT_HORIZON_S,
    START_POSITION_TOLERANCE_RAD,
    START_VELOCITY_TOLERANCE_RAD_S,
    JointLimits,
)
from drapecell.core.messages import JointTrajectory
from drapecell.core.motion.trajectory import Trajectory
from drapecell.core.motion.validate import structure_problem, validate_trajectory

from ..protocol_parts import command_time_problem

LIMIT_SLACK = 1e-9


def to_trajectory(message: JointTrajectory, arm_limits: JointLimits) -> Trajectory:
    """The message's samples as a Trajectory carrying the limits it states it was planned for."""
    stated = JointLimits(
        tuple(message.joint_names),
        arm_limits.lower,
        arm_limits.upper,
        np.asarray(message.max_dq),
        np.asarray(message.max_ddq),
        np.asarray(message.max_dddq),
    )
    return Trajectory(
        tuple(message.joint_names),
        message.dt,
        np.asarray(message.q, dtype=float),
        np.asarray(message.dq, dtype=float),
        np.asarray(message.ddq, dtype=float),
        stated,
        id=message.id,
    )


def check(
    message: JointTrajectory,
    arm_limits: JointLimits,
    q_now: np.ndarray,
    dq_now: np.ndarray,
    known_tools: frozenset[str] = frozenset(),
    now: float | None = None,
) -> tuple[str, Trajectory | None]:
    """('' and the trajectory) if the arm can run ``message`` from its present state, else (reason, None)."""
    now = time.time() if now is None else now
    stale = command_time_problem(message.t, now)  # too old, or from too far in the future
    if stale:
        return stale, None
    if message.start_at is not None:
        ahead = message.start_at - now
        if not np.isfinite(message.start_at) or ahead > START_AT_HORIZON_S or ahead < -COMMAND_STALE_S:
            return f"start_at is {ahead:.2f} s from now (allowed: -{COMMAND_STALE_S:.1f} to {START_AT_HORIZON_S:.1f} s)", None
    if tuple(message.joint_names) != tuple(arm_limits.names):
        return f"joint_names {message.joint_names} do not match this arm's {list(arm_limits.names)}", None
    dof = len(arm_limits.names)
    for field, mine in (("max_dq", arm_limits.max_velocity), ("max_ddq", arm_limits.max_acceleration), ("max_dddq", arm_limits.max_jerk)):
        stated = np.asarray(getattr(message, field), dtype=float)
        if stated.shape != (dof,) or not np.all(np.isfinite(stated)) or np.any(stated <= 0):
            return f"{field} must be {dof} positive numbers, got {getattr(message, field)}", None
        over = np.flatnonzero(stated > mine * (1 + LIMIT_SLACK))
        if over.size:
            j = over[0]
            return f"{field}[{j}] = {stated[j]:.4g} exceeds this arm's {arm_limits.names[j]} limit {mine[j]:.4g}", None
    for action in message.actions:
        if action.tool not in known_tools:
            return f"action at sample {action.at}: this arm has no tool {action.tool!r}", None
        if action.at >= len(message.q):
            return f"action at sample {action.at}: the trajectory has only {len(message.q)} samples", None
    try:
        traj = to_trajectory(message, arm_limits)
    except ValueError as exc:  # ragged lists do not make an array
        return f"q, dq and ddq must be rectangular K × {dof} lists ({exc})", None
    problem = structure_problem(traj)
    if problem:
        return problem, None
    report = validate_trajectory(traj, traj.limits)
    if not report.ok:
        return report.first_failure(), None
    start_error = np.abs(traj.q[0] - q_now)
    j = int(np.argmax(start_error))
    if start_error[j] > START_POSITION_TOLERANCE_RAD:
        return (
            f"discontinuous with the arm: q[0] {arm_limits.names[j]} = {traj.q[0][j]:.4f} rad but the arm is at {q_now[j]:.4f} rad"
        ), None
    velocity_error = np.abs(traj.dq[0] - dq_now)
    j = int(np.argmax(velocity_error))
    if velocity_error[j] > START_VELOCITY_TOLERANCE_RAD_S:
        return (
            f"discontinuous with the arm: dq[0] {arm_limits.names[j]} = {traj.dq[0][j]:.4f} rad/s but the arm moves at {dq_now[j]:.4f}",
            None,
        )
    if np.max(np.abs(traj.dq[-1])) > START_VELOCITY_TOLERANCE_RAD_S or np.max(np.abs(traj.ddq[-1])) > 1e-3:
        return "does not end at rest (dq and ddq of the last sample must be zero)", None
    return "", traj
