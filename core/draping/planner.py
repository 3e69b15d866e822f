"""The whole grid drape planned from a mould, a ply and the grid tool (FlexDraper Fig. 2).

map the ply (fishnet) → cup targets r_mold(pick point) → preshape and hover pose → wave →
timed grid and arm motions, every one validated. Pure: no I/O; the skill calls it in ``plan``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import PlanningError
from ..limits import APPROACH_TCP_SPEED_M_S, GRID_TRAJECTORY_DT_S
from ..motion.ik import IkSolver
from ..motion.joint_moves import rest_to_rest
from ..motion.trajectory import Trajectory
from ..motion.validate import validate_trajectory
from ..robot import RobotModel
from .fishnet import FibreNet, inside_polygon, net_for_outline
from .grid_model import GridModel
from .preshape import Preshape, plan_preshape
from .quality import ply_cell_shear
from .schedule import GridMotion, check_grid, synchronized, wave_motion
from .surface import MeshSurface
from .tool_kinematics import CupLayout
from .waves import Wave, plan_wave, strategy_for


@dataclass
class DrapeRequest:
    outline: np.ndarray  # (V, 2) ply polygon [m]
    fibre_angle_rad: float
    locking_angle_rad: float
    start_on_ply: np.ndarray  # (2,) ply point laid first (the net's start) [m]
    start_on_mould: np.ndarray  # (3,) mould point it goes to, base frame [m]
    reference: np.ndarray  # (3,) the 0° direction on the mould (mould x axis), base frame
    strategy: str | None = None  # None: from the fibre angle
    front_angle_rad: float | None = None
    net_spacing_m: float = 0.005
    clearance_m: float = 0.02
    lowest_touch_stroke_m: float = 0.04
    approach_m: float = 0.15
    wave_speed_m_s: float = 0.1
    cup_edge_margin_m: float = 0.01
    speed_fraction: float = 0.5
    free_move_tcp_speed_m_s: float = 0.5


@dataclass
class DrapeDesign:
    """Everything the plan decided, for execution, quality and pictures."""

    net: FibreNet
    surface: MeshSurface
    request: DrapeRequest
    model: GridModel
    layout: CupLayout
    active: np.ndarray  # (N,) bool
    cup_uv: np.ndarray  # (A, 2) pick points of the active cups on the ply
    targets: np.ndarray  # (A, 3) base frame
    preshape: Preshape
    wave: Wave
    land_sample: np.ndarray  # (A,) wave sample at which each active cup is down
    arm: list[Trajectory] = field(default_factory=list)  # approach+preshape, descend, retract
    grid: list[GridMotion] = field(default_factory=list)  # preshape, wave, lift-off
    q_hover: np.ndarray | None = None

    def summary(self) -> dict:
        shear = np.abs(ply_cell_shear(self.net, self.request.outline))
        return {
            "strategy": self.wave.strategy,
            "first_cup": int(np.flatnonzero(self.active)[self.wave.first_cup]),
            "active_cups": int(self.active.sum()),
            "net_nodes": int(np.isfinite(self.net.nodes[..., 0]).sum()),
            "net_nodes_on_rim_extension": int(self.net.extended.sum()),
            "net_residual_m": self.net.residual_m,
            "max_shear_deg": float(np.degrees(shear.max())),
            "cells_over_locking": int((shear > self.request.locking_angle_rad).sum()),
            "max_tilt_deg": float(np.degrees(self.preshape.tilt.max())),
            "touch_stroke_mm": [float(self.preshape.touch[self.active].min() * 1000), float(self.preshape.touch[self.active].max() * 1000)],
            "wave_s": float(self.grid[1].duration) if len(self.grid) > 1 else None,
        }


def pick_points(layout: CupLayout, outline: np.ndarray, centre: np.ndarray, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Each cup's point on the ply (ply centre under the tool centre; u = x, v = −y) and whether
    it holds ply: its centre lies on the ply at least ``margin`` from the edge."""
    uv = centre + layout.positions[:, :2] * np.array([1.0, -1.0])
    return uv, _strictly_inside(uv, outline, margin)


def _strictly_inside(uv: np.ndarray, outline: np.ndarray, margin: float) -> np.ndarray:
    a, b = outline, np.roll(outline, -1, axis=0)
    ab = b - a
    t = np.clip(((uv[:, None] - a[None]) * ab[None]).sum(-1) / (ab * ab).sum(-1), 0, 1)
    dist = np.linalg.norm(uv[:, None] - (a[None] + t[..., None] * ab[None]), axis=-1).min(axis=1)
    return inside_polygon(uv, outline) & (dist >= margin - 1e-12)


def design_drape(surface: MeshSurface, request: DrapeRequest, model: GridModel, layout: CupLayout) -> DrapeDesign:
    """Map the ply, place the cups, preshape and wave (no timing of the arm yet)."""
    r = request
    net = net_for_outline(surface, r.outline, r.start_on_ply, r.start_on_mould, r.reference, r.fibre_angle_rad, r.net_spacing_m)
    uv_all, active = pick_points(layout, r.outline, r.start_on_ply, r.cup_edge_margin_m)
    if active.sum() < 2:
        raise PlanningError("grid drape: fewer than two cups lie on the ply; check the outline and its units (metres)")
    cup_uv = uv_all[active]
    targets = net.map(cup_uv, surface)
    if surface.project(targets).extended.any():
        raise PlanningError("grid drape: part of the ply falls off the mould (a cup target lies past the mould's rim)")
    start = surface.project(net.map(r.start_on_ply[None], surface))
    pre = plan_preshape(
        surface, layout, model, active, targets, start.points[0], start.normals[0], r.reference, r.clearance_m, r.lowest_touch_stroke_m
    )
    strategy = r.strategy or strategy_for(r.fibre_angle_rad)
    rows_cols = np.c_[np.flatnonzero(active) // model.cols, np.flatnonzero(active) % model.cols]
    wave = plan_wave(
        strategy,
        rows_cols,
        layout.positions[active, :2],
        pre.touch[active],
        model.pitch_m,
        r.wave_speed_m_s,
        r.fibre_angle_rad,
        r.front_angle_rad,
    )
    return DrapeDesign(net, surface, r, model, layout, active, cup_uv, targets, pre, wave, np.zeros(0, dtype=int))


def _timed(move, robot: RobotModel, cap: float, fraction: float) -> Trajectory:
    """``move(fraction)`` slowed until the TCP speed cap and every joint limit hold."""
    for _ in range(8):
        traj = move(fraction)
        arm = traj[0] if isinstance(traj, tuple) else traj
        report = validate_trajectory(arm, robot.limits, robot=robot, tcp_speed_limit=cap)
        if report.ok:
            return traj
        speed = next(c for c in report.checks if c.name == "TCP speed")
        if speed.ok:
            raise PlanningError(f"grid drape: arm motion fails validation: {report.first_failure()}")
        fraction *= 0.97 * cap / speed.worst
    raise PlanningError(f"grid drape: could not meet the TCP speed cap {cap} m/s")


def time_drape(
    design: DrapeDesign, robot: RobotModel, q_start: np.ndarray, arm_dt: float, s_start: np.ndarray | None = None
) -> DrapeDesign:
    """Add the timed arm and grid motions to ``design`` (robot: the arm with the grid as its tool)."""
    r, model, pre = design.request, design.model, design.preshape
    s_start = np.zeros(model.size) if s_start is None else s_start
    ik = IkSolver(robot)
    T_hover = pre.T_base_tcp
    T_approach = T_hover.copy()
    T_approach[:3, 3] -= T_hover[:3, 2] * r.approach_m
    try:
        q_approach = ik.solve(T_approach, q_start)
        q_hover = ik.solve(T_hover, q_approach)
    except PlanningError as exc:
        raise PlanningError(f"grid drape: the hover pose over the mould is out of reach: {exc}") from exc
    grid_limits = model.limits()
    arm_limits = robot.limits
    approach, preshape = _timed(
        lambda f: synchronized(
            q_start, q_approach, arm_limits.scaled(f), s_start, pre.pre, grid_limits.scaled(min(1.0, f * 2)), arm_dt, GRID_TRAJECTORY_DT_S
        ),
        robot,
        r.free_move_tcp_speed_m_s,
        r.speed_fraction,
    )
    descend = _timed(lambda f: rest_to_rest(q_approach, q_hover, arm_limits.scaled(f), arm_dt), robot, APPROACH_TCP_SPEED_M_S, 0.3)
    retract = _timed(lambda f: rest_to_rest(q_hover, q_approach, arm_limits.scaled(f), arm_dt), robot, APPROACH_TCP_SPEED_M_S, 0.3)
    cups = [int(c) for c in np.flatnonzero(design.active)]
    g_pre = GridMotion("preshape", GRID_TRAJECTORY_DT_S, preshape, [(0, cups, True)])
    wave, land = wave_motion(pre.pre, pre.touch, design.active, design.wave.touchdown_s, grid_limits, GRID_TRAJECTORY_DT_S)
    from ..motion.joint_moves import state_to_state

    lift = GridMotion(
        "lift-off", GRID_TRAJECTORY_DT_S, state_to_state(pre.touch, np.zeros(model.size), grid_limits, GRID_TRAJECTORY_DT_S).q
    )
    for motion in (g_pre, wave, lift):
        check_grid(motion, model, grid_limits)
    design.arm, design.grid, design.land_sample, design.q_hover = [approach, descend, retract], [g_pre, wave, lift], land, q_hover
    return design
