"""From a tool path to a validated joint trajectory: IK, timing, validation in one call.

This is what a contact skill's ``plan`` calls for each stroke. It is pure (no I/O) and raises
:class:`PlanningError` naming the path point or the failed check, so ``drapecell plan`` can print
one line. The free move from wherever the arm is to the stroke's start is separate
(:func:`joint_moves.rest_to_rest`), because only the skill knows where the arm will be.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from ..limits import (
    APPROACH_CLEARANCE_M,
    APPROACH_TCP_SPEED_M_S,
    COLLABORATIVE_TCP_SPEED_M_S,
    PATH_DEVIATION_TOLERANCE_M,
    PATH_ORIENTATION_TOLERANCE_RAD,
    PATH_SPACING_M,
    JointLimits,
)
from ..robot import RobotModel
from .ik import IkSolver
from .path_ik import JointPath, PathIkSettings, solve_path_ik
from .path_timing import DEFAULT_DT, TimedPath, TimingSettings, time_joint_path
from .surface_path import CONTACT, ToolPath, surface_path
from .trajectory import Trajectory
from .validate import ValidationReport, validate_trajectory


@dataclass
class PathPlan:
    """Everything planned for one stroke; ``tool_path`` is in the robot's ``base`` frame."""

    tool_path: ToolPath
    joint_path: JointPath
    timed: TimedPath
    report: ValidationReport
    tcp_speed_limit: np.ndarray  # per trajectory sample [m/s], as validated

    @property
    def trajectory(self) -> Trajectory:
        return self.timed.trajectory


def plan_tool_path(
    robot: RobotModel,
    path: ToolPath,
    q_seed: np.ndarray,
    *,
    T_world_base: np.ndarray | None = None,
    contact_speed: float = COLLABORATIVE_TCP_SPEED_M_S,
    approach_speed: float = APPROACH_TCP_SPEED_M_S,
    limits: JointLimits | None = None,
    dt: float = DEFAULT_DT,
    path_tolerance: float = PATH_DEVIATION_TOLERANCE_M,
    orientation_tolerance: float = PATH_ORIENTATION_TOLERANCE_RAD,
    ik: IkSolver | None = None,
    ik_settings: PathIkSettings | None = None,
    timing_settings: TimingSettings | None = None,
) -> PathPlan:
    """IK, jerk-limited timing and validation of a world-frame tool path.

    Args:
        robot: the arm with the tool's ``T_flange_tcp``.
        path: TCP poses in ``world`` (from :func:`surface_path`).
        q_seed: joint state near the wanted IK branch (the arm's state before the stroke).
        T_world_base: where the robot's ``base`` frame is in the cell (identity: world = base).
        contact_speed: TCP speed cap on contact points [m/s].
        approach_speed: TCP speed cap on approach and retract points [m/s].
        limits: joint limits for timing (default: the robot's; pass ``robot.limits.scaled(f)`` to go slower).
        ik: a placo solver for ``robot`` to reuse across strokes.

    Raises:
        PlanningError: from IK (with the path point), timing, or the first failed validation check.
    """
    limits = limits or robot.limits
    T_base_world = np.linalg.inv(np.eye(4) if T_world_base is None else np.asarray(T_world_base, dtype=float))
    base_path = path.transformed(T_base_world)
    joint_path = solve_path_ik(robot, base_path, q_seed, settings=ik_settings, ik=ik)
    cap_points = np.where(path.kind == CONTACT, contact_speed, approach_speed).astype(float)
    timed = time_joint_path(joint_path, limits, tcp_speed_limit=cap_points, dt=dt, settings=timing_settings)
    cap_samples = _cap_at_samples(path, cap_points, timed.s)
    report = validate_trajectory(
        timed.trajectory,
        limits,
        robot=robot,
        tcp_speed_limit=cap_samples,
        reference_path=base_path.T,
        path_tolerance=path_tolerance,
        orientation_tolerance=orientation_tolerance,
    )
    if not report.ok:
        raise PlanningError(f"the timed stroke fails validation: {report.first_failure()}")
    return PathPlan(base_path, joint_path, timed, report, cap_samples)


def _cap_at_samples(path: ToolPath, cap_points: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The TCP cap at each sample: the larger cap of the path interval the sample lies in."""
    interval = np.clip(np.searchsorted(path.s, s, side="right") - 1, 0, path.points - 2)
    return np.maximum(cap_points[interval], cap_points[interval + 1])


def plan_surface_stroke(
    robot: RobotModel,
    points: np.ndarray,
    normals: np.ndarray,
    q_seed: np.ndarray,
    *,
    T_world_mould: np.ndarray | None = None,
    T_world_base: np.ndarray | None = None,
    depth: float = 0.0,
    yaw_rad: float = 0.0,
    tilt_rad: float = 0.0,
    clearance: float = APPROACH_CLEARANCE_M,
    spacing: float = PATH_SPACING_M,
    smoothing: float = 0.0,
    **planning,
) -> PathPlan:
    """A curve on the mould (points and outward normals in the mould frame) to a validated stroke.

    The surface-path options are those of :func:`surface_path`; ``planning`` goes to
    :func:`plan_tool_path` (speeds, limits, dt, tolerances, a reusable ``ik``).
    """
    path = surface_path(
        points,
        normals,
        T_world_mould=T_world_mould,
        depth=depth,
        yaw_rad=yaw_rad,
        tilt_rad=tilt_rad,
        clearance=clearance,
        spacing=spacing,
        smoothing=smoothing,
    )
    return plan_tool_path(robot, path, q_seed, T_world_base=T_world_base, **planning)
