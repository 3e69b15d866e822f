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

from . import progress as planning_progress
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
    cached = getattr(recipe, "mould_context", None)  # loaded (and its features maybe extracted) by validation
    if cached is not None:
        return cached
    return mould_from_spec(recipe.model.mould, recipe.base_dir)


def mould_from_spec(spec: Any, base_dir: Path) -> MouldContext | None:
    """A recipe's ``mould`` section loaded: the mesh (paths relative to ``base_dir``) in the base frame."""
    if spec is None:
        return None
    from .geometry.mesh import load_mesh

    T = pose_from_xyz_rpy(spec.pose.position, deg_to_rad(spec.pose.rpy_deg))
    path = (Path(base_dir) / spec.mesh).resolve()
    return MouldContext(
        path,
        T,
        load_mesh(path, units=spec.units, pose=T, flip=spec.flip, drape_side=spec.drape_side, drape_within_deg=spec.drape_within_deg),
    )


def material_of(recipe: Recipe) -> Any:
    from .materials import Material

    ply = recipe.model.ply
    return Material() if ply is None else Material.from_deg(ply.material.name, ply.material.locking_angle_deg)


def initial_joints(recipe: Recipe) -> np.ndarray:
    """Where a dry run assumes the arm starts: the sim start pose, or the robot's home."""
    joints = recipe.model.cell.initial_joints_deg
    return HOME_JOINTS_RAD.copy() if joints is None else deg_to_rad(joints)


@dataclass
class PlanScene:
    """What every step of one plan shares, loaded once: the recipe, its plugins' tools and
    selectors, the bare robot model, the mould (mesh and features) and the ply's material. A plan
    file refers to these by name rather than copying them (core/plan_file.py), so the plan that
    is loaded again shares one scene too."""

    recipe: Recipe
    host: PluginHost
    robot: Any
    mould: MouldContext | None
    tools: dict[str, Any]
    selectors: dict[str, Any]
    material: Any

    @classmethod
    def of(cls, recipe: Recipe, host: PluginHost) -> "PlanScene":
        return cls(
            recipe,
            host,
            load_robot(recipe.model.cell.robot),
            load_mould(recipe),
            host.offered("tool"),
            host.offered("tool_selector"),
            material_of(recipe),
        )

    def context(self, step_index: int, cobot: str, q_start: np.ndarray) -> PlanContext:
        """What a skill plans step ``step_index`` for arm ``cobot`` with, starting at ``q_start`` [rad]."""
        return PlanContext(
            recipe=self.recipe,
            robot=self.robot,
            q_start=q_start,
            named_poses=self.recipe.model.cell.poses,
            dt=CONTROL_DT_S,
            step_index=step_index,
            cobot=cobot,
            mould=self.mould,
            tools=self.tools,
            selectors=self.selectors,
            material=self.material,
            feature_planners=self.host.offered("feature_planner"),
        )


def plan_steps(
    recipe: Recipe, q_starts: dict[str, np.ndarray], host: PluginHost, progress=lambda i, skill: None, scene: PlanScene | None = None
) -> list[Plan]:
    """Plan every step in order; each arm's next step starts where its previous plan ended."""
    skills = host.skills()
    scene = scene or PlanScene.of(recipe, host)
    q_now = {name: np.asarray(q, dtype=float) for name, q in q_starts.items()}
    plans = []
    for i, (step, params) in enumerate(zip(recipe.model.steps, recipe.step_params)):
        progress(i, step.skill)
        planning_progress.step_started(i, step.skill)
        arm = recipe.cobot_for(i)
        ctx = scene.context(i, arm, q_now[arm])
        try:
            plan = skills[step.skill].plan(ctx, params)
        except DrapecellError as exc:
            raise PlanningError(f"step {i} ({step.skill}): {exc}") from exc
        except Exception as exc:  # a plugin's own bug: name the plugin, not a framework traceback
            owner = host.owner("skill", step.skill) or "?"
            raise PlanningError(f"step {i} ({step.skill}): plugin {owner!r} raised {type(exc).__name__} while planning: {exc}") from exc
        if plan.q_end is not None:
            q_now[arm] = plan.q_end
        plans.append(plan)
        planning_progress.step_done()
    return plans
