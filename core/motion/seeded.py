"""Path IK with good seeds built in, and a Cartesian step a skill can hand to ``Plan`` as is.

A local IK solver follows the arm configuration it is seeded in; seeded far from the branch the
path wants, it reports "out of reach" for a pose the arm reaches easily. So a path is tried from
a short list of seeds, best first: the closed-form solution of the path's first pose nearest the
arm's present state (UR arms), the step's start state, the present state, the other closed-form
solutions, then the start state with the wrist turned (a tool face pointing off the flange axis
and turned half round about the surface normal needs a wrist far from both).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import PlanningError
from ..limits import APPROACH_TCP_SPEED_M_S, COLLABORATIVE_TCP_SPEED_M_S
from ..robot import RobotModel
from .ik import IkSolver
from .joint_moves import rest_to_rest
from .plan import PathPlan, plan_tool_path
from .surface_path import ToolPath
from .trajectory import Trajectory
from .ur_analytic import nearest_first, ur_geometry, ur_ik
from .validate import validate_trajectory

WRIST_SEED_TURNS_RAD = ((0.0, 0.5 * np.pi), (0.0, -0.5 * np.pi), (0.0, np.pi), (0.5 * np.pi, 0.0), (-0.5 * np.pi, 0.0))
FREE_MOVE_FRACTION = 0.5  # of the joint limits, for the free move to a path's first pose


def analytic_solutions(robot: RobotModel, T_tcp: np.ndarray, q_near: np.ndarray) -> list[np.ndarray]:
    """Every closed-form IK solution of a TCP pose within the joint limits, nearest ``q_near``
    first (empty for an arm that is not a UR)."""
    try:
        geometry = ur_geometry(robot)
    except ValueError:
        return []
    T_flange = T_tcp @ np.linalg.inv(robot.T_flange_tcp)
    return nearest_first(ur_ik(geometry, T_flange), np.asarray(q_near, dtype=float), robot.limits.lower, robot.limits.upper)


def ik_seeds(
    q_start: np.ndarray, q_now: np.ndarray, robot: RobotModel | None = None, T_first: np.ndarray | None = None
) -> Iterator[np.ndarray]:
    """Where path IK starts, best first (see the module docstring)."""
    solutions = analytic_solutions(robot, T_first, q_now) if robot is not None and T_first is not None else []
    yield from solutions[:1]
    yield q_start
    yield q_now
    yield from solutions[1:]
    for d4, d6 in WRIST_SEED_TURNS_RAD:
        q = np.array(q_start, dtype=float)
        q[3] += d4
        q[5] += d6
        yield q


def plan_path_seeded(
    robot: RobotModel, path: ToolPath, q_start: np.ndarray, *, q_now: np.ndarray | None = None, ik: IkSolver | None = None, **options: Any
) -> PathPlan:
    """:func:`drapecell.core.motion.plan.plan_tool_path` from the first seed of :func:`ik_seeds`
    that plans; ``options`` are its keyword arguments (speeds [m/s], ``dt`` [s], tolerances).
    Raises PlanningError with the last seed's reason when none does."""
    q_now = np.asarray(q_start if q_now is None else q_now, dtype=float)
    ik = ik or IkSolver(robot)
    error: PlanningError | None = None
    for seed in ik_seeds(np.asarray(q_start, dtype=float), q_now, robot, path.T[0]):
        try:
            return plan_tool_path(robot, path, seed, ik=ik, **options)
        except PlanningError as exc:
            error = exc
    raise PlanningError(f"no IK seed reaches the whole path: {error}")


@dataclass
class CartesianStep:
    """One trajectory (a free joint move to the path, then the path) and the checks it must pass.

    ``validation`` is what ``Plan.validation`` wants for it: ``drapecell plan`` and the runtime
    re-check the trajectory against the TCP speed caps and the reference path with it (without
    it only the joint limits are checked). ``tcp_from_flange`` is the TCP it was planned at
    (``Plan.tcps``).
    """

    trajectory: Trajectory
    validation: dict[str, Any]
    tcp_from_flange: np.ndarray
    path_plan: PathPlan = field(repr=False)


def cartesian_step(
    robot: RobotModel,
    path: ToolPath,
    q_start: np.ndarray,
    dt: float,
    *,
    contact_speed: float = COLLABORATIVE_TCP_SPEED_M_S,
    approach_speed: float = APPROACH_TCP_SPEED_M_S,
    free_fraction: float = FREE_MOVE_FRACTION,
    **options: Any,
) -> CartesianStep:
    """Plan ``path`` (TCP poses in the robot's base frame, at ``robot``'s TCP) from ``q_start``:
    seeded path IK, jerk-limited timing, a rest-to-rest joint move to its first configuration at
    ``free_fraction`` of the joint limits, validation of the whole. Speeds in m/s, ``dt`` in s."""
    planned = plan_path_seeded(robot, path, q_start, contact_speed=contact_speed, approach_speed=approach_speed, dt=dt, **options)
    stroke = planned.trajectory
    q0 = stroke.q[0]
    if np.abs(q0 - np.asarray(q_start, dtype=float)).max() > 1e-9:
        move = rest_to_rest(np.asarray(q_start, dtype=float), q0, robot.limits.scaled(free_fraction), dt)
        joined = move.then(stroke)
        start = move.samples - 1
    else:
        joined, start = stroke, 0
    joined = dataclasses.replace(joined, limits=stroke.limits)
    caps = np.concatenate([np.full(start, np.inf), planned.tcp_speed_limit])
    checks = {"tcp_speed_limit": caps, "reference_path": path.T, "reference_samples": slice(start, joined.samples)}
    report = validate_trajectory(joined, robot.limits, robot=robot, **checks)
    if not report.ok:
        raise PlanningError(f"the path with its free move fails validation: {report.first_failure()}")
    return CartesianStep(joined, checks, np.asarray(robot.T_flange_tcp, dtype=float), planned)
