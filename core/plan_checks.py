"""Every trajectory of a plan checked with the one validation function, at the TCP it carries.

`drapecell plan` reports these checks per step; `drapecell run` repeats them on a plan it did not
plan itself (a plan file, a cached plan) against the arm it is connected to, so a plan made for
other limits or another arm never reaches a driver.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .motion.validate import validate_trajectory
from .robot import RobotModel
from .skill import Plan


class RobotsByTcp:
    """One arm model per flange→TCP transform, built once (a model costs a URDF parse)."""

    def __init__(self, bare: RobotModel) -> None:
        self.bare = bare
        self._robots: dict[bytes, RobotModel] = {}

    def at(self, T_flange_tcp: np.ndarray) -> RobotModel:
        key = np.round(np.asarray(T_flange_tcp, dtype=float), 12).tobytes()
        if key not in self._robots:
            self._robots[key] = RobotModel(self.bare.name, self.bare.urdf, T_flange_tcp=np.asarray(T_flange_tcp, dtype=float))
        return self._robots[key]


def check_plan(plan: Plan, robots: RobotsByTcp, tools: dict[str, Any]) -> list[dict]:
    """One report dict per trajectory ({"trajectory", "id", "duration_s", "ok", "checks", …})."""
    reports = []
    for k, traj in enumerate(plan.trajectories):
        robot = robots.at(plan.tcp_of(k, tools))
        extra = plan.validation[k] if k < len(plan.validation) else {}
        report = validate_trajectory(traj, robot.limits, robot=robot, **extra)
        reports.append({"trajectory": k, "id": traj.id, "duration_s": traj.duration, **report.as_dict()})
    return reports


def first_failure(reports: list[dict]) -> str:
    """'' when every check passed; else the first failed check as one line."""
    for r in reports:
        for c in r["checks"]:
            if not c["ok"]:
                return f"trajectory {r['trajectory']}: {c['name']}: {c['worst']:.4g} > {c['limit']:.4g} at sample {c['sample']}"
    return ""


def plan_verdicts(plans: list[Plan], robot: RobotModel, tools: dict[str, Any]) -> list[str]:
    """Each step's :func:`first_failure` under :func:`check_plan` ('' = every check passed): what
    a plan file's manifest keeps, so a run of that file need not repeat the checks that depend only
    on the plan and the robot model (both fixed by the file's hashes)."""
    robots = RobotsByTcp(robot)
    return [first_failure(check_plan(plan, robots, tools)) for plan in plans]


def recheck_for_arm(
    plans: list[Plan],
    robot: RobotModel,
    tools: dict[str, Any],
    joint_names: dict[str, tuple],
    verdicts: list[str | None] | None = None,
) -> str:
    """Check plans loaded from a file against ``robot``'s limits and each arm's reported joint names;
    '' when all pass, else one line naming the step, the trajectory and the check.

    Every trajectory's joint names and joint checks (position, velocity, acceleration, jerk,
    continuity) are checked against the arm here. ``verdicts`` are the plan file's own verdicts of
    the full check (:func:`plan_verdicts`, made when the file was written from the same plan, robot
    model and tools): a step whose verdict is '' skips only the TCP checks (speed, path
    deviation), whose result those hashed inputs fix; a step without a verdict gets the full
    check; a step whose verdict is a failure is refused with it."""
    robots = RobotsByTcp(robot)
    for i, plan in enumerate(plans):
        names = joint_names.get(plan.device)
        for k, traj in enumerate(plan.trajectories):
            if names is not None and tuple(traj.joint_names) != tuple(names):
                return (
                    f"step {i} ({plan.skill}) trajectory {k}: planned for joints {list(traj.joint_names)}, "
                    f"arm {plan.device!r} has {list(names)}"
                )
            if (
                tuple(traj.limits.names) != tuple(robot.limits.names)
                or np.any(traj.limits.max_velocity > robot.limits.max_velocity + 1e-12)
                or np.any(traj.limits.max_acceleration > robot.limits.max_acceleration + 1e-12)
                or np.any(traj.limits.max_jerk > robot.limits.max_jerk + 1e-12)
            ):
                return f"step {i} ({plan.skill}) trajectory {k}: planned for limits beyond the arm's ({robot.name})"
        verdict = verdicts[i] if verdicts is not None and i < len(verdicts) else None
        if verdict is None:
            failure = first_failure(check_plan(plan, robots, tools))
        elif verdict:
            failure = verdict
        else:
            joint_reports = [
                {"trajectory": k, **validate_trajectory(traj, robot.limits).as_dict()} for k, traj in enumerate(plan.trajectories)
            ]
            failure = first_failure(joint_reports)
        if failure:
            return f"step {i} ({plan.skill}) {failure}"
        refused = [d for d in plan.device_checks() if not d["ok"]]
        if refused:
            return f"step {i} ({plan.skill}) {refused[0]['device']} {refused[0]['motion']}: {refused[0]['problem']}"
    return ""
