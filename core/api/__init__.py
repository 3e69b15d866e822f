"""drapecell's public plugin API: everything a skill, tool, selector or driver plugin may use.

Built-in skills and plugins import only from here (a test enforces it), so everything behind this
module may move. Names load on first use (importing ``drapecell.api`` itself is cheap: a tool
plugin does not pay for IK or the contact model). ``docs/plugins.md`` describes the hooks and their
contracts; ``docs/architecture.md`` the layers behind this surface.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_WHERE: dict[str, str] = {
    # the skill contract
    "Params": "drapecell.core.skill",
    "Plan": "drapecell.core.skill",
    "PlanContext": "drapecell.core.skill",
    "CheckContext": "drapecell.core.skill",
    "StepResult": "drapecell.core.skill",
    "Status": "drapecell.core.skill",
    "StepStatus": "drapecell.core.skill",
    "Control": "drapecell.core.skill",
    "Skill": "drapecell.core.skill",
    # hook markers
    "hookimpl": "drapecell.core.hookspecs",
    "hookspec": "drapecell.core.hookspecs",
    # errors
    "DrapecellError": "drapecell.core.errors",
    "PlanningError": "drapecell.core.errors",
    "PluginError": "drapecell.core.errors",
    "RecipeError": "drapecell.core.errors",
    "Problem": "drapecell.core.errors",
    # motion: trajectories and joint moves
    "Trajectory": "drapecell.core.motion.trajectory",
    "rest_to_rest": "drapecell.core.motion.joint_moves",
    "through_waypoints": "drapecell.core.motion.joint_moves",
    # motion: surface paths
    "ToolPath": "drapecell.core.motion.surface_path",
    "surface_path": "drapecell.core.motion.surface_path",
    "line_path": "drapecell.core.motion.surface_path",
    "APPROACH": "drapecell.core.motion.surface_path",
    "CONTACT": "drapecell.core.motion.surface_path",
    "RETRACT": "drapecell.core.motion.surface_path",
    # motion: IK, path IK with seeds, timing
    "IkSolver": "drapecell.core.motion.ik",
    "PathPlan": "drapecell.core.motion.plan",
    "plan_tool_path": "drapecell.core.motion.plan",
    "CartesianStep": "drapecell.core.motion.seeded",
    "cartesian_step": "drapecell.core.motion.seeded",
    "plan_path_seeded": "drapecell.core.motion.seeded",
    "ik_seeds": "drapecell.core.motion.seeded",
    "analytic_solutions": "drapecell.core.motion.seeded",
    "JointPath": "drapecell.core.motion.path_ik",
    "PathIkSettings": "drapecell.core.motion.path_ik",
    "solve_path_ik": "drapecell.core.motion.path_ik",
    # motion: timing
    "TimedPath": "drapecell.core.motion.path_timing",
    "TimingSettings": "drapecell.core.motion.path_timing",
    "time_joint_path": "drapecell.core.motion.path_timing",
    "BatchKinematics": "drapecell.core.motion.kinematics",
    # motion: validation
    "ValidationReport": "drapecell.core.motion.validate",
    "validate_trajectory": "drapecell.core.motion.validate",
    # the robot
    "RobotModel": "drapecell.core.robot",
    "load_robot": "drapecell.core.robot",
    "pose_from_xyz_rpy": "drapecell.core.robot",
    # units and limits
    "deg_to_rad": "drapecell.core.units",
    "JointLimits": "drapecell.core.limits",
    "COLLABORATIVE_MAX_FORCE_N": "drapecell.core.limits",
    "COLLABORATIVE_TCP_SPEED_M_S": "drapecell.core.limits",
    "APPROACH_TCP_SPEED_M_S": "drapecell.core.limits",
    "PRESSING_TOLERANCE_M": "drapecell.core.limits",
    "GRID_START_TOLERANCE_M": "drapecell.core.limits",
    # mould features
    "Features": "drapecell.core.geometry.features",
    "EdgeFeature": "drapecell.core.geometry.features",
    "AreaFeature": "drapecell.core.geometry.features",
    "extract_features": "drapecell.core.geometry.features",
    "EDGE_KINDS": "drapecell.core.geometry.features",
    "AREA_KINDS": "drapecell.core.geometry.features",
    "predicted_max_shear_rad": "drapecell.core.geometry.drape",
    "boundary_loops": "drapecell.core.geometry.topology",
    "MouldContext": "drapecell.core.planning",
    "load_mould": "drapecell.core.planning",
    "Material": "drapecell.core.materials",
    # tool specs
    "ToolLimits": "drapecell.core.tools",
    "tcp_offset": "drapecell.core.tools",
    "ContactFace": "drapecell.core.tools",
    "SqueegeeSpec": "drapecell.core.tools",
    "RollerSpec": "drapecell.core.tools",
    "StampSpec": "drapecell.core.tools",
    "CombinedToolSpec": "drapecell.core.tools",
    "SuctionGridSpec": "drapecell.core.tools",
    "tool_faces": "drapecell.core.tools",
    "face_of": "drapecell.core.tools",
    "is_multi_face": "drapecell.core.tools",
    # tool selection
    "HUMAN": "drapecell.core.selection",
    "Check": "drapecell.core.selection",
    "Decision": "drapecell.core.selection",
    "Selection": "drapecell.core.selection",
    "ToolSelector": "drapecell.core.selection",
    # the contact-planning library: tool bodies and the mould
    "ToolGeometry": "drapecell.core.contact.collision",
    "MouldDistance": "drapecell.core.contact.collision",
    "body_clearance": "drapecell.core.contact.collision",
    "tool_geometry": "drapecell.core.contact.collision",
    "face_geometry": "drapecell.core.contact.collision",
    "squeegee_geometry": "drapecell.core.contact.collision",
    "roller_geometry": "drapecell.core.contact.collision",
    "stamp_geometry": "drapecell.core.contact.collision",
    "coarse": "drapecell.core.contact.collision",
    # the contact-planning library: force
    "ContactProfile": "drapecell.core.contact.force",
    "face_contact": "drapecell.core.contact.force",
    "depth_for_force": "drapecell.core.contact.force",
    "area_stiffness": "drapecell.core.contact.force",
    "force_cap": "drapecell.core.contact.force",
    "series_stiffness": "drapecell.core.contact.force",
    "silicone_stiffness": "drapecell.core.contact.force",
    "blade_stiffness": "drapecell.core.contact.force",
    # the contact-planning library: coverage
    "Coverage": "drapecell.core.contact.coverage",
    "FeatureSamples": "drapecell.core.contact.coverage",
    "coverage": "drapecell.core.contact.coverage",
    "feature_samples": "drapecell.core.contact.coverage",
    "first_pressed_by": "drapecell.core.contact.coverage",
    "short_of_full": "drapecell.core.contact.shortfall",
    "shortfall_text": "drapecell.core.contact.shortfall",
    # the contact-planning library: strokes, plans, execution
    "Workspace": "drapecell.core.contact.strokes",
    "Face": "drapecell.core.contact.strokes",
    "Stroke": "drapecell.core.contact.strokes",
    "ContactPlan": "drapecell.core.contact.strokes",
    "FreeMoveBlocked": "drapecell.core.contact.strokes",
    "make_face": "drapecell.core.contact.strokes",
    "mounted_face": "drapecell.core.contact.strokes",
    "plan_stroke": "drapecell.core.contact.strokes",
    "relink": "drapecell.core.contact.strokes",
    "first_holding": "drapecell.core.contact.strokes",
    "pressing_depth": "drapecell.core.contact.strokes",
    "regulate_depth": "drapecell.core.contact.strokes",
    "make_plan": "drapecell.core.contact.strokes",
    "planned_touch": "drapecell.core.contact.strokes",
    "execute_contact": "drapecell.core.contact.judgement",
    "evaluate_executed": "drapecell.core.contact.judgement",
    "stations": "drapecell.core.contact.strokes",
    # the contact-planning library: feature planners per tool kind
    "FeaturePlanner": "drapecell.core.contact.planners",
    # planning pieces in parallel (a process pool or a Dask cluster), the plan the same as serial
    "map_units": "drapecell.core.plan_parallel",
    "worker_cache": "drapecell.core.plan_parallel",
    "sharing": "drapecell.core.plan_parallel",
    "shared": "drapecell.core.plan_parallel",
    "planner_for": "drapecell.core.contact.planners",
    "feature_problems": "drapecell.core.contact.checks",
    "mounted_problems": "drapecell.core.contact.checks",
    "stamp_tiles": "drapecell.core.contact",
    # cell execution helpers
    "execute_trajectories": "drapecell.core.cell",
    "grid_message": "drapecell.core.cell_grid",
    # driver backends
    "DriverBackend": "drapecell.core.driver_api",
    # suction-grid draping
    "DrapeDesign": "drapecell.core.draping.planner",
    "DrapeRequest": "drapecell.core.draping.planner",
    "design_drape": "drapecell.core.draping.planner",
    "time_drape": "drapecell.core.draping.planner",
    "GridModel": "drapecell.core.draping.grid_model",
    "stroke_problem": "drapecell.core.draping.grid_model",
    "MeshSurface": "drapecell.core.draping.surface",
    "assess": "drapecell.core.draping.quality",
    "CupLayout": "drapecell.core.draping.tool_kinematics",
    "cup_positions": "drapecell.core.draping.tool_kinematics",
    "shear_picture": "drapecell.core.draping.figures",
    "wave_picture": "drapecell.core.draping.figures",
    # learned models
    "PredictorEntry": "drapecell.core.learning.predictors",
    "entries_in": "drapecell.core.learning.predictors",
    "ToolScorerEntry": "drapecell.core.learning.tool_scorer",
    "regions_of": "drapecell.core.learning.regions",
    # progress of planning (features planned / total, for the progress bars and events)
    "progress": "drapecell.core",
    # pictures: a fraction as a person reads it, never rounding a shortfall away
    "percent": "drapecell.core.plots",
    # the plugin host
    "load_plugins": "drapecell.core.plugins",
}

if TYPE_CHECKING:
    from drapecell.core.skill import Params, Plan, PlanContext, CheckContext, StepResult, Status, StepStatus, Control, Skill
    from drapecell.core.hookspecs import hookimpl, hookspec
    from drapecell.core.errors import DrapecellError, PlanningError, PluginError, RecipeError, Problem
    from drapecell.core.motion.trajectory import Trajectory
    from drapecell.core.motion.joint_moves import rest_to_rest, through_waypoints
    from drapecell.core.motion.surface_path import ToolPath, surface_path, line_path, APPROACH, CONTACT, RETRACT
    from drapecell.core.motion.ik import IkSolver
    from drapecell.core.motion.plan import PathPlan, plan_tool_path
    from drapecell.core.motion.seeded import CartesianStep, cartesian_step, plan_path_seeded, ik_seeds, analytic_solutions
    from drapecell.core.motion.path_ik import JointPath, PathIkSettings, solve_path_ik
    from drapecell.core.motion.path_timing import TimedPath, TimingSettings, time_joint_path
    from drapecell.core.motion.kinematics import BatchKinematics
    from drapecell.core.motion.validate import ValidationReport, validate_trajectory
    from drapecell.core.robot import RobotModel, load_robot, pose_from_xyz_rpy
    from drapecell.core.units import deg_to_rad
    from drapecell.core.limits import (
        JointLimits,
        COLLABORATIVE_MAX_FORCE_N,
        COLLABORATIVE_TCP_SPEED_M_S,
        APPROACH_TCP_SPEED_M_S,
        PRESSING_TOLERANCE_M,
        GRID_START_TOLERANCE_M,
    )
    from drapecell.core.geometry.features import Features, EdgeFeature, AreaFeature, extract_features, EDGE_KINDS, AREA_KINDS
    from drapecell.core.geometry.drape import predicted_max_shear_rad
    from drapecell.core.geometry.topology import boundary_loops
    from drapecell.core.planning import MouldContext, load_mould
    from drapecell.core.materials import Material
    from drapecell.core.tools import (
        ToolLimits,
        tcp_offset,
        ContactFace,
        SqueegeeSpec,
        RollerSpec,
        StampSpec,
        CombinedToolSpec,
        SuctionGridSpec,
        tool_faces,
        face_of,
        is_multi_face,
    )
    from drapecell.core.selection import HUMAN, Check, Decision, Selection, ToolSelector
    from drapecell.core.contact.collision import (
        ToolGeometry,
        MouldDistance,
        body_clearance,
        tool_geometry,
        face_geometry,
        squeegee_geometry,
        roller_geometry,
        stamp_geometry,
        coarse,
    )
    from drapecell.core.contact.force import (
        ContactProfile,
        face_contact,
        depth_for_force,
        area_stiffness,
        force_cap,
        series_stiffness,
        silicone_stiffness,
        blade_stiffness,
    )
    from drapecell.core.contact.coverage import Coverage, FeatureSamples, coverage, feature_samples, first_pressed_by
    from drapecell.core.contact.shortfall import short_of_full, shortfall_text
    from drapecell.core.plan_parallel import map_units, shared, sharing, worker_cache
    from drapecell.core.contact.strokes import (
        Workspace,
        Face,
        Stroke,
        ContactPlan,
        FreeMoveBlocked,
        make_face,
        mounted_face,
        plan_stroke,
        relink,
        first_holding,
        pressing_depth,
        regulate_depth,
        make_plan,
        planned_touch,
        stations,
    )
    from drapecell.core.contact.judgement import execute_contact, evaluate_executed
    from drapecell.core.contact.planners import FeaturePlanner, planner_for
    from drapecell.core.contact.checks import feature_problems, mounted_problems
    from drapecell.core.contact import stamp_tiles
    from drapecell.core.cell import execute_trajectories
    from drapecell.core.cell_grid import grid_message
    from drapecell.core.driver_api import DriverBackend
    from drapecell.core.draping.planner import DrapeDesign, DrapeRequest, design_drape, time_drape
    from drapecell.core.draping.grid_model import GridModel, stroke_problem
    from drapecell.core.draping.surface import MeshSurface
    from drapecell.core.draping.quality import assess
    from drapecell.core.draping.tool_kinematics import CupLayout, cup_positions
    from drapecell.core.draping.figures import shear_picture, wave_picture
    from drapecell.core.plots import percent
    from drapecell.core import progress
    from drapecell.core.learning.predictors import PredictorEntry, entries_in
    from drapecell.core.learning.tool_scorer import ToolScorerEntry
    from drapecell.core.learning.regions import regions_of
    from drapecell.core.plugins import load_plugins

__all__ = [
    "Params",
    "Plan",
    "PlanContext",
    "CheckContext",
    "StepResult",
    "Status",
    "StepStatus",
    "Control",
    "Skill",
    "hookimpl",
    "hookspec",
    "DrapecellError",
    "PlanningError",
    "PluginError",
    "RecipeError",
    "Problem",
    "Trajectory",
    "rest_to_rest",
    "through_waypoints",
    "ToolPath",
    "surface_path",
    "line_path",
    "APPROACH",
    "CONTACT",
    "RETRACT",
    "IkSolver",
    "PathPlan",
    "plan_tool_path",
    "CartesianStep",
    "cartesian_step",
    "plan_path_seeded",
    "ik_seeds",
    "analytic_solutions",
    "JointPath",
    "PathIkSettings",
    "solve_path_ik",
    "TimedPath",
    "TimingSettings",
    "time_joint_path",
    "BatchKinematics",
    "ValidationReport",
    "validate_trajectory",
    "RobotModel",
    "load_robot",
    "pose_from_xyz_rpy",
    "deg_to_rad",
    "JointLimits",
    "COLLABORATIVE_MAX_FORCE_N",
    "COLLABORATIVE_TCP_SPEED_M_S",
    "APPROACH_TCP_SPEED_M_S",
    "PRESSING_TOLERANCE_M",
    "GRID_START_TOLERANCE_M",
    "Features",
    "EdgeFeature",
    "AreaFeature",
    "extract_features",
    "EDGE_KINDS",
    "AREA_KINDS",
    "predicted_max_shear_rad",
    "boundary_loops",
    "MouldContext",
    "load_mould",
    "Material",
    "ToolLimits",
    "tcp_offset",
    "ContactFace",
    "SqueegeeSpec",
    "RollerSpec",
    "StampSpec",
    "CombinedToolSpec",
    "SuctionGridSpec",
    "tool_faces",
    "face_of",
    "is_multi_face",
    "HUMAN",
    "Check",
    "Decision",
    "Selection",
    "ToolSelector",
    "ToolGeometry",
    "MouldDistance",
    "body_clearance",
    "tool_geometry",
    "face_geometry",
    "squeegee_geometry",
    "roller_geometry",
    "stamp_geometry",
    "coarse",
    "ContactProfile",
    "face_contact",
    "depth_for_force",
    "area_stiffness",
    "force_cap",
    "series_stiffness",
    "silicone_stiffness",
    "blade_stiffness",
    "Coverage",
    "FeatureSamples",
    "coverage",
    "feature_samples",
    "first_pressed_by",
    "short_of_full",
    "shortfall_text",
    "Workspace",
    "Face",
    "Stroke",
    "ContactPlan",
    "FreeMoveBlocked",
    "make_face",
    "mounted_face",
    "plan_stroke",
    "relink",
    "map_units",
    "worker_cache",
    "sharing",
    "shared",
    "first_holding",
    "pressing_depth",
    "regulate_depth",
    "make_plan",
    "planned_touch",
    "execute_contact",
    "evaluate_executed",
    "stations",
    "FeaturePlanner",
    "planner_for",
    "feature_problems",
    "mounted_problems",
    "stamp_tiles",
    "execute_trajectories",
    "grid_message",
    "DriverBackend",
    "DrapeDesign",
    "DrapeRequest",
    "design_drape",
    "time_drape",
    "GridModel",
    "stroke_problem",
    "MeshSurface",
    "assess",
    "CupLayout",
    "cup_positions",
    "shear_picture",
    "wave_picture",
    "PredictorEntry",
    "entries_in",
    "ToolScorerEntry",
    "regions_of",
    "percent",
    "progress",
    "load_plugins",
]


def __getattr__(name: str) -> Any:
    """Load ``name`` from the module behind it on first use (PEP 562)."""
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'drapecell.api' has no attribute {name!r}")
    module = importlib.import_module(where)
    try:
        value = getattr(module, name)
    except AttributeError:  # a submodule offered whole (``stamp_tiles``)
        value = importlib.import_module(f"{where}.{name}")
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
