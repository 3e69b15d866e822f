"""``move``: through named joint or Cartesian poses, each leg a jerk-limited ruckig move.

Cartesian poses are solved by IK seeded from the previous pose, so a sequence stays on one
arm configuration. The whole move is slowed uniformly (ruckig limits scaled by f, f², f³ give
the same path f times slower) until the TCP speed cap of the recipe holds.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from drapecell.api import (
    IkSolver,
    Params,
    Plan,
    PlanContext,
    PlanningError,
    StepResult,
    deg_to_rad,
    execute_trajectories,
    hookimpl,
    pose_from_xyz_rpy,
    through_waypoints,
    validate_trajectory,
)


class MoveParams(Params):
    through: list[str] = Field(min_length=1, description="names of poses in cell.poses, visited in order")
    speed_fraction: float = Field(0.5, gt=0.0, le=1.0, description="fraction of the arm's collaborative joint limits")
    tcp_speed_m_s: float | None = Field(None, gt=0.0, description="TCP speed cap [m/s]; default: the recipe's free-move cap")


class MoveSkill:
    name: ClassVar[str] = "move"
    Params: ClassVar[type[MoveParams]] = MoveParams

    def check(self, params: MoveParams, recipe) -> list[tuple[tuple, str]]:
        known = recipe.cell.poses
        return [
            (("through", i), f"unknown pose {name!r}; poses in cell.poses: {', '.join(sorted(known)) or 'none'}")
            for i, name in enumerate(params.through)
            if name not in known
        ]

    def plan(self, ctx: PlanContext, params: MoveParams) -> Plan:
        robot = ctx.robot
        ik = None
        waypoints = [np.asarray(ctx.q_start, dtype=float)]
        for name in params.through:
            pose = ctx.named_poses[name]
            if pose.joints_deg is not None:
                waypoints.append(deg_to_rad(pose.joints_deg))
                continue
            ik = ik or IkSolver(robot)
            target = pose_from_xyz_rpy(pose.position, deg_to_rad(pose.rpy_deg))
            try:
                waypoints.append(ik.solve(target, waypoints[-1]))
            except PlanningError as exc:
                raise PlanningError(f"move: pose {name!r}: {exc}") from exc
        cap = params.tcp_speed_m_s or ctx.recipe.model.safety.free_move_tcp_speed_m_s
        cap = min(cap, ctx.recipe.model.safety.free_move_tcp_speed_m_s)
        fraction = params.speed_fraction
        for _ in range(6):
            traj = through_waypoints(waypoints, robot.limits.scaled(fraction), ctx.dt)
            report = validate_trajectory(traj, robot.limits, robot=robot, tcp_speed_limit=cap)
            speed = next(c for c in report.checks if c.name == "TCP speed")
            if report.ok:
                return Plan(
                    self.name,
                    ctx.cobot,
                    [traj],
                    validation=[{"tcp_speed_limit": cap}],
                    summary=f"through {', '.join(params.through)} in {traj.duration:.2f} s "
                    f"(peak TCP speed {speed.worst:.2f} m/s, cap {cap:.2f})",
                    metrics={"speed_fraction": fraction, "peak_tcp_speed_m_s": speed.worst, "validation": report.as_dict()},
                )
            if speed.ok:
                raise PlanningError(f"move: planned motion fails validation: {report.first_failure()}")
            fraction *= 0.98 * cap / speed.worst
        raise PlanningError(f"move: could not meet the TCP speed cap {cap} m/s")

    def execute(self, plan: Plan, cell, control) -> StepResult:
        return execute_trajectories(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list[MoveSkill]:
    return [MoveSkill()]
