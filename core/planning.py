"""Planning a recipe: the context every skill plans in, and all steps planned before motion.

The runtime (before executing) and `drapecell plan` (a dry run, no cell) share this, so what is
previewed is what runs. All I/O — reading the mould mesh — happens here, before any skill's
``plan`` is called; features are computed once, on first use, and shared by all steps.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import DrapecellError, PlanningError
from .plugins import PluginHost
from .recipe import Recipe
from .robot import HOME_JOINTS_RAD, load_robot, pose_from_xyz_rpy
from .skill import Plan, PlanContext
from .units import deg_to_rad

CONTROL_DT_S = 0.002  # trajectories are sampled at the driver's 500 Hz


@dataclass
class MouldContext:
    """The recipe's mould, loaded once: its mesh in the robot's base frame and its features."""

    path: Path
    T_base_mould: np.ndarray
    mesh: Any  # core.geometry.mesh.Mesh, in the base frame
    _features: Any = field(default=None, repr=False)

    def features(self) -> Any:
        """Feature extraction (default thresholds), computed on first use and cached."""
        if self._features is None:
            from .geometry.features import extract_features

            self._features = extract_features(self.mesh)
        return self._features


def load_mould(recipe: Recipe) -> MouldContext | None:
    spec = recipe.model.mould
    if spec is None:
        return None
    from .geometry.mesh import load_mesh

    T = pose_from_xyz_rpy(spec.pose.position, deg_to_rad(spec.pose.rpy_deg))
    path = recipe.resolve(spec.mesh)
    return MouldContext(path, T, load_mesh(path, units=spec.units, pose=T, flip=spec.flip))


def material_of(recipe: Recipe) -> Any:
    from .materials import Material

    ply = recipe.model.ply
    return Material() if ply is None else Material.from_deg(ply.material.name, ply.material.locking_angle_deg)


def initial_joints(recipe: Recipe) -> np.ndarray:
    """Where a dry run assumes the arm starts: the sim start pose, or the robot's home."""
    joints = recipe.model.cell.initial_joints_deg
    return HOME_JOINTS_RAD.copy() if joints is None else deg_to_rad(joints)


def plan_steps(recipe: Recipe, q_starts: dict[str, np.ndarray], host: PluginHost,
               progress=lambda i, skill: None) -> list[Plan]:
    """Plan every step in order; each arm's next step starts where its previous plan ended."""
    skills = host.skills()
    robot = load_robot(recipe.model.cell.robot)
    mould = load_mould(recipe)
    tools = host.offered("tool")
    selectors = host.offered("tool_selector")
    material = material_of(recipe)
    q_now = {name: np.asarray(q, dtype=float) for name, q in q_starts.items()}
    plans = []
    for i, (step, params) in enumerate(zip(recipe.model.steps, recipe.step_params)):
        progress(i, step.skill)
        arm = recipe.cobot_for(i)
        ctx = PlanContext(recipe=recipe, robot=robot, q_start=q_now[arm], named_poses=recipe.model.cell.poses,
                          dt=CONTROL_DT_S, step_index=i, cobot=arm, mould=mould, tools=tools, selectors=selectors,
                          material=material)
        try:
            plan = skills[step.skill].plan(ctx, params)
        except DrapecellError as exc:
            raise PlanningError(f"step {i} ({step.skill}): {exc}") from exc
        if plan.q_end is not None:
            q_now[arm] = plan.q_end
        plans.append(plan)
    return plans
