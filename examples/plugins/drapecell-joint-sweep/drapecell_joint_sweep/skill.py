"""``joint_sweep``: swing one joint back and forth around where it is, then return.

Commissioning a cell, one wants to see that the tool's hoses and cables follow a wrist turn
without snagging; this skill does exactly that, with the framework's jerk-limited moves.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from drapecell.api import (
    Params,
    Plan,
    PlanContext,
    PlanningError,
    StepResult,
    deg_to_rad,
    execute_trajectories,
    hookimpl,
    through_waypoints,
)


class SweepParams(Params):
    joint: str = Field(description="joint name, e.g. wrist_3_joint")
    amplitude_deg: float = Field(gt=0.0, le=180.0, description="swing to each side [deg]")
    cycles: int = Field(1, ge=1, le=10)
    speed_fraction: float = Field(0.3, gt=0.0, le=1.0, description="fraction of the arm's joint limits")


class JointSweep:
    name: ClassVar[str] = "joint_sweep"
    Params: ClassVar[type[SweepParams]] = SweepParams

    def check(self, params: SweepParams, ctx) -> list:
        """The joint must exist on the recipe's robot: located by ``drapecell validate``."""
        from drapecell.api import load_robot

        names = list(load_robot(ctx.recipe.cell.robot).joint_names)
        return [] if params.joint in names else [(("joint",), f"no joint {params.joint!r}; joints: {', '.join(names)}")]

    def plan(self, ctx: PlanContext, params: SweepParams) -> Plan:
        names = list(ctx.robot.joint_names)
        if params.joint not in names:
            raise PlanningError(f"joint_sweep: no joint {params.joint!r}; joints: {', '.join(names)}")
        j = names.index(params.joint)
        centre = np.asarray(ctx.q_start, dtype=float)
        swing = np.zeros_like(centre)
        swing[j] = deg_to_rad(params.amplitude_deg)
        waypoints = [centre]
        for _ in range(params.cycles):
            waypoints += [centre + swing, centre - swing]
        waypoints.append(centre)
        traj = through_waypoints(waypoints, ctx.robot.limits.scaled(params.speed_fraction), ctx.dt)
        return Plan(
            self.name, ctx.cobot, [traj], summary=f"{params.joint} ±{params.amplitude_deg:g}° × {params.cycles} in {traj.duration:.2f} s"
        )

    def execute(self, plan: Plan, cell, control) -> StepResult:
        return execute_trajectories(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list[JointSweep]:
    return [JointSweep()]
