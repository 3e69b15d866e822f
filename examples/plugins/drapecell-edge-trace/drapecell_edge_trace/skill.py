"""``edge_trace``: run the mounted tool's TCP along one of the mould's edges, a standoff off the surface.

Before a ply goes on, one checks that the cell's registration of the mould is right: the tool's
tip, held a little off the surface, should follow the edge the CAD says is there. Everything
comes from the public API: the mould's features, surface paths, path IK with seeds built in
(``cartesian_step``), and ``Plan.validation`` so ``drapecell plan`` checks the TCP's speed and its
deviation from the path, not only the joint limits.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from drapecell.api import (
    EdgeFeature,
    MouldDistance,
    Params,
    Plan,
    PlanContext,
    PlanningError,
    RobotModel,
    StepResult,
    cartesian_step,
    execute_trajectories,
    feature_problems,
    hookimpl,
    surface_path,
)

STEP_M = 0.004  # spacing of the points along the edge
NORMAL_SMOOTHING_M = 0.004  # a sharp edge has no normal: the mould's normals are averaged across it


class EdgeTraceParams(Params):
    feature: str = Field(description="an edge of the mould, e.g. 'edge-0' (drapecell analyze lists them)")
    standoff_m: float = Field(0.02, gt=0.0, le=0.2, description="TCP distance off the surface [m]")
    speed_m_s: float = Field(0.05, gt=0.0, le=0.25, description="TCP speed along the edge [m/s]")
    approach_m: float = Field(0.03, ge=0.0, le=0.2, description="approach and retract along the normal [m]")


def edge_points(feature: EdgeFeature) -> np.ndarray:
    """The edge's longest line, resampled every STEP_M."""
    line = max(feature.polylines, key=len)
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    t = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / STEP_M)), 1) + 1)
    return np.stack([np.interp(t, s, line[:, k]) for k in range(3)], axis=1)


def outward_normals(mould: MouldDistance, points: np.ndarray) -> np.ndarray:
    """Mean of the mould normals a little around each point (either side of a sharp crease)."""
    offsets = NORMAL_SMOOTHING_M * np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], dtype=float)
    total = np.zeros_like(points)
    for d in offsets:
        _, _, faces = mould.query(points + d)
        total += mould.face_normals[faces]
    return total / np.linalg.norm(total, axis=1, keepdims=True)


class EdgeTrace:
    name: ClassVar[str] = "edge_trace"
    Params: ClassVar[type[EdgeTraceParams]] = EdgeTraceParams

    def check(self, params: EdgeTraceParams, ctx) -> list:
        return feature_problems(ctx, [params.feature], ("feature",), self.name)

    def plan(self, ctx: PlanContext, params: EdgeTraceParams) -> Plan:
        if ctx.mould is None:
            raise PlanningError("edge_trace: the recipe has no mould")
        edges = {f.id: f for f in ctx.mould.features().edges}
        if params.feature not in edges:
            raise PlanningError(f"edge_trace: the mould has no edge {params.feature!r}; edges: {', '.join(edges) or 'none'}")
        points = edge_points(edges[params.feature])
        normals = outward_normals(MouldDistance(ctx.mould.mesh), points)
        # depth < 0: the TCP stays ``standoff_m`` out along the normal
        path = surface_path(points, normals, depth=-params.standoff_m, clearance=params.approach_m, smoothing=0.0005)
        tool = ctx.tools.get(ctx.recipe.model.cell.tool) if ctx.recipe.model.cell.tool else None
        tcp = np.eye(4) if tool is None else np.asarray(tool.tcp_from_flange, dtype=float)
        robot = RobotModel(ctx.robot.name, ctx.robot.urdf, T_flange_tcp=tcp)
        try:
            step = cartesian_step(robot, path, ctx.q_start, ctx.dt, contact_speed=params.speed_m_s)
        except PlanningError as exc:
            raise PlanningError(f"edge_trace: {params.feature}: {exc}") from exc
        length = float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
        return Plan(
            self.name,
            ctx.cobot,
            [step.trajectory],
            summary=f"{params.feature} ({length * 1000:.0f} mm) at {params.standoff_m * 1000:.0f} mm standoff "
            f"in {step.trajectory.duration:.1f} s",
            tool_paths=[path.T],
            tool=tool.name if tool is not None else None,
            validation=[step.validation],
            tcps=[step.tcp_from_flange],
            metrics={"edge_length_m": length, "standoff_m": params.standoff_m},
        )

    def execute(self, plan: Plan, cell, control) -> StepResult:
        return execute_trajectories(plan, cell, control)


@hookimpl
def drapecell_register_skills() -> list[EdgeTrace]:
    return [EdgeTrace()]
