"""``grid_wave_drape``: FlexDraper's wave drape of a whole ply with the suction grid.

plan: the ply from the recipe is mapped onto the mould (kinematic fishnet), each cup's pick
point gets its target on the mould, the grid preshapes the ply while the arm brings it over the
drape location, the arm lowers it to the clearance, and the cups touch down in a square or
skewed wave with suction released at each touchdown; every arm and grid motion is validated.
execute: both drivers run it — the first phase starts together (the grid at ``start_at``, the
arm's trajectory sent at that instant); the outcome is judged from the drivers' own state
streams (where the cups really are) against the paper's tolerances.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from drapecell.api import (
    GRID_START_TOLERANCE_M,
    Control,
    CupLayout,
    DrapeDesign,
    DrapeRequest,
    FeaturePlanner,
    GridModel,
    MeshSurface,
    Params,
    Plan,
    PlanContext,
    PlanningError,
    RobotModel,
    Status,
    StepResult,
    assess,
    cup_positions,
    design_drape,
    grid_message,
    hookimpl,
    stroke_problem,
    time_drape,
)

START_LEAD_S = 0.2  # the grid starts this long after its trajectory is sent; the arm's goes at that instant


class GridWaveParams(Params):
    grid: str = Field("grid", description="name of the grid driver in cell.drivers")
    tool: str = Field("suction_grid", description="the grid tool's spec (drapecell plugins)")
    strategy: Literal["auto", "square", "skewed"] = Field("auto", description="auto: square for 0/90 plies, skewed for ±45")
    front_angle_deg: float | None = Field(None, description="skewed wave: front direction in the tool plane (default: along a fibre)")
    start_on_mould_m: list[float] = Field(
        default_factory=lambda: [0.0, 0.0],
        min_length=2,
        max_length=2,
        description="where the ply's start point goes: [x, y] in the mould frame, projected onto it",
    )
    start_on_ply_m: list[float] | None = Field(None, min_length=2, max_length=2, description="default: the outline's centroid")
    clearance_m: float = Field(0.02, gt=0.0, le=0.05, description="preshape: the ply this far above the mould")
    wave_speed_m_s: float = Field(0.1, gt=0.0, le=0.3)
    net_spacing_m: float = Field(0.005, ge=0.001, le=0.05, description="fibre-net cell size")
    approach_m: float = Field(0.15, gt=0.0, le=0.5, description="approach height above the hover pose")
    speed_fraction: float = Field(0.5, gt=0.0, le=1.0)


@dataclass
class GridWavePlan(Plan):
    design: DrapeDesign | None = None
    grid_name: str = "grid"
    robot: Any = None  # the arm with the grid as its tool, for the outcome

    @property
    def duration(self) -> float:
        """The step as it runs: approach with preshape (together), descend, wave, lift-off, retract
        (the wave and the lift-off move only the grid, the arm stands)."""
        if self.design is None or len(self.design.grid) != 3 or len(self.trajectories) != 3:
            return super().duration
        arm, grid = self.trajectories, self.design.grid
        return float(max(arm[0].duration, grid[0].duration) + arm[1].duration + grid[1].duration + grid[2].duration + arm[2].duration)

    def device_checks(self) -> list[dict[str, Any]]:
        """Each grid motion against the grid's limits (the driver's own stroke check), its suction
        events against its samples and cups, and each start against where the last one ended."""
        if self.design is None:
            return []
        model = self.design.model
        n = model.size
        bounds = [np.full(n, v) for v in (model.max_speed_m_s, model.max_acceleration_m_s2, model.max_jerk_m_s3)]
        checks, previous = [], None
        for motion in self.design.grid:
            problem = stroke_problem(motion.stroke, motion.dt, model, *bounds)
            for at, cups, _ in motion.suction:
                if problem:
                    break
                if not 0 <= at < len(motion.stroke):
                    problem = f"suction event at sample {at}: the motion has {len(motion.stroke)} samples"
                elif any(not 0 <= c < n for c in cups):
                    problem = f"suction event at sample {at} names a cup outside 0..{n - 1}"
            if not problem and previous is not None:
                jump = np.abs(motion.stroke[0] - previous.stroke[-1])
                i = int(np.argmax(jump))
                if jump[i] > GRID_START_TOLERANCE_M:
                    problem = (
                        f"starts {jump[i] * 1000:.2f} mm from where {previous.name} ended on {model.label(i)} "
                        f"(the driver allows {GRID_START_TOLERANCE_M * 1000:.2f} mm)"
                    )
            checks.append(
                {
                    "device": self.grid_name,
                    "motion": motion.name,
                    "samples": int(len(motion.stroke)),
                    "duration_s": float(motion.duration),
                    "ok": not problem,
                    "problem": problem,
                }
            )
            previous = motion
        return checks


@dataclass
class GridWaveResult(StepResult):
    """A StepResult that also carries the design and outcome for recorders (not written to events)."""

    design: DrapeDesign | None = field(default=None, repr=False)
    achieved: np.ndarray | None = field(default=None, repr=False)


def _ply_request(ctx: PlanContext, params: GridWaveParams) -> DrapeRequest:
    recipe = ctx.recipe.model
    if recipe.ply is None or ctx.mould is None:
        raise PlanningError("grid_wave_drape needs the recipe's mould and ply sections")
    outline = np.asarray(recipe.ply.outline, dtype=float)
    T = ctx.mould.T_base_mould
    x, y = params.start_on_mould_m
    above = T @ np.array([x, y, 10.0, 1.0])
    return DrapeRequest(
        outline=outline,
        fibre_angle_rad=math.radians(recipe.ply.fibre_angle_deg),
        locking_angle_rad=ctx.material.locking_angle_rad,
        start_on_ply=np.asarray(params.start_on_ply_m, dtype=float) if params.start_on_ply_m else _centroid(outline),
        start_on_mould=above[:3] - T[:3, 2] * 10.0,
        reference=T[:3, 0].copy(),
        strategy=None if params.strategy == "auto" else params.strategy,
        front_angle_rad=None if params.front_angle_deg is None else math.radians(params.front_angle_deg),
        net_spacing_m=params.net_spacing_m,
        clearance_m=params.clearance_m,
        approach_m=params.approach_m,
        wave_speed_m_s=params.wave_speed_m_s,
        speed_fraction=params.speed_fraction,
        free_move_tcp_speed_m_s=recipe.safety.free_move_tcp_speed_m_s,
    )


def _centroid(polygon: np.ndarray) -> np.ndarray:
    x, y = polygon[:, 0], polygon[:, 1]
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)


class GridWaveDrapeSkill:
    name: ClassVar[str] = "grid_wave_drape"
    Params: ClassVar[type[GridWaveParams]] = GridWaveParams

    def check(self, params: GridWaveParams, recipe) -> list[tuple[tuple, str]]:
        grids = [d.name for d in recipe.cell.drivers if d.kind == "grid"]
        if params.grid not in grids:
            return [(("grid",), f"no grid driver named {params.grid!r} in cell.drivers; grids: {', '.join(grids) or 'none'}")]
        return []

    def plan(self, ctx: PlanContext, params: GridWaveParams) -> Plan:
        spec = ctx.tools.get(params.tool)
        if spec is None or getattr(spec, "kind", "") != "suction_grid":
            raise PlanningError(f"grid_wave_drape: no suction-grid tool {params.tool!r} (tools: {', '.join(ctx.tools) or 'none'})")
        model = GridModel(rows=spec.rows, cols=spec.cols, pitch_m=spec.pitch_m, stroke_m=spec.stroke_m)
        layout = CupLayout(spec.cup_positions())
        request = _ply_request(ctx, params)
        surface = MeshSurface(ctx.mould.mesh)
        design = design_drape(surface, request, model, layout)
        robot = RobotModel(ctx.robot.name, ctx.robot.urdf, T_flange_tcp=np.asarray(spec.tcp_from_flange))
        design = time_drape(design, robot, ctx.q_start, ctx.dt)
        cap = request.free_move_tcp_speed_m_s
        summary = design.summary()
        return GridWavePlan(
            self.name,
            ctx.cobot,
            design.arm,
            tool=params.tool,
            summary=(
                f"{summary['strategy']} wave over {summary['active_cups']} cups, max shear "
                f"{summary['max_shear_deg']:.1f}° (locks at {math.degrees(request.locking_angle_rad):.0f}°), "
                f"wave {summary['wave_s']:.1f} s"
            ),
            metrics={"design": summary},
            validation=[{"tcp_speed_limit": cap}, {"tcp_speed_limit": cap}, {"tcp_speed_limit": cap}],
            design=design,
            grid_name=params.grid,
            robot=robot,
        )

    def execute(self, plan: GridWavePlan, cell, control: Control) -> StepResult:
        started = time.monotonic()
        design = plan.design
        arm, grid = cell.cobot(plan.device), cell.grid(plan.grid_name)
        model = design.model
        state = grid.wait_state()  # an idle latch from a heartbeat gap was reset by the runtime before the step
        if np.max(np.abs(np.asarray(state.stroke) - design.grid[0].stroke[0])) > 1e-3:
            return StepResult(Status.FAILED, "grid strokes are not where the plan starts (retract the grid first)")
        limits = model.limits()

        def message(motion, start_at=None):
            return grid_message(
                f"{plan.grid_name}-{motion.name}-{time.monotonic_ns()}",
                model.rows,
                model.cols,
                motion.dt,
                motion.stroke,
                motion.suction,
                limits.max_velocity,
                limits.max_acceleration,
                limits.max_jerk,
                start_at=start_at,
            )

        def fail(outcome, done, phase):
            return StepResult(
                outcome.status,
                f"{phase}: {outcome.reason}",
                done,
                time.monotonic() - started,
                {"stopped_at_sample": outcome.index, "of_samples": outcome.total},
            )

        # 1. approach + preshape, started together
        first = message(design.grid[0], start_at=time.time() + START_LEAD_S)
        grid.send(first)
        results: dict[str, Any] = {}
        follower = threading.Thread(target=lambda: results.setdefault("grid", grid.follow(first.id, control)), daemon=True)
        follower.start()
        outcome = arm.execute(design.arm[0], control, control.status_listener, start_at=first.start_at)
        follower.join()
        for o in (outcome, results["grid"]):
            if o.status is not Status.SUCCEEDED:
                if outcome.status is Status.SUCCEEDED:
                    arm.stop("grid failed")
                return fail(o, 0, "approach and preshape")
        # 2. descend to the clearance over the drape location
        outcome = arm.execute(design.arm[1], control, control.status_listener)
        if outcome.status is not Status.SUCCEEDED:
            return fail(outcome, 1, "descend")
        # 3. the wave
        wave = message(design.grid[1])
        outcome = grid.execute(wave, control, control.status_listener)  # a safety hold shows as paused
        if outcome.status is not Status.SUCCEEDED:
            return fail(outcome, 2, "wave")
        final_grid = grid.wait_state(lambda s: s.trajectory_id is None)
        final_arm = arm.wait_state()
        T = plan.robot.fk(np.asarray(final_arm.q))
        achieved = cup_positions(design.layout, T, np.asarray(final_grid.stroke), design.preshape.axes)[design.active]
        report = assess(
            design.net,
            design.surface,
            design.request.outline,
            design.request.reference,
            design.cup_uv,
            design.targets,
            achieved,
            design.request.locking_angle_rad,
        )
        # 4. lift off, 5. retract
        outcome = grid.execute(message(design.grid[2]), control, control.status_listener)
        if outcome.status is not Status.SUCCEEDED:
            return fail(outcome, 3, "lift-off")
        outcome = arm.execute(design.arm[2], control, control.status_listener)
        if outcome.status is not Status.SUCCEEDED:
            return fail(outcome, 4, "retract")
        metrics = {
            "quality": report.as_dict(),
            "design": plan.metrics.get("design", {}),
            "suction_released": int(sum(len(e[1]) for e in design.grid[1].suction)),
            "released_now": int(np.sum(~np.asarray(final_grid.suction)[design.active])),
        }
        status = Status.SUCCEEDED if report.ok else Status.FAILED
        reason = (
            ""
            if report.ok
            else "drape out of tolerance: "
            + ", ".join(
                k for k, ok in (("contour", report.contour_ok), ("fibre angle", report.fibre_ok), ("shear", report.shear_ok)) if not ok
            )
        )
        return GridWaveResult(status, reason, 5, time.monotonic() - started, metrics, design=design, achieved=achieved)


def plan_whole_ply(ctx: PlanContext, tool, decisions: list) -> Plan:
    """auto_drape's whole-ply planner for a suction grid: the recipe's ply with the cell's first grid driver."""
    grids = [d.name for d in ctx.recipe.model.cell.drivers if d.kind == "grid"]
    if not grids:
        raise PlanningError(f"auto_drape: the suction grid {tool.name!r} is mounted but cell.drivers has no grid driver")
    return GridWaveDrapeSkill().plan(ctx, GridWaveParams(grid=grids[0], tool=tool.name))


def execute_whole_ply(plan: Plan, cell, control: Control) -> StepResult:
    """Run a plan of :func:`plan_whole_ply`; the step's summary says who did what."""
    result = GridWaveDrapeSkill().execute(plan, cell, control)
    result.metrics["summary"] = (
        [f"{o['feature']:<8} {o['face']}: {plan.summary}" for o in plan.metrics["order"]]
        + [f"{o['feature']:<8} another tool: {o['reason']}" for o in plan.metrics["other_tool"]]
        + [f"{p['feature']:<8} person: {p['reason']}" for p in plan.metrics["human"]]
    )
    return result


@hookimpl
def drapecell_register_feature_planners() -> list:
    return [
        FeaturePlanner("suction_grid", ("double_curved", "single_curved", "flat"), plan_ply=plan_whole_ply, execute_ply=execute_whole_ply)
    ]


@hookimpl
def drapecell_register_skills() -> list[GridWaveDrapeSkill]:
    return [GridWaveDrapeSkill()]
