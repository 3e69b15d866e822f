"""Preshape: where the tool hovers and which strokes shape the held ply like the mould below.

FlexDraper preshapes the ply to approximate the mould and holds the tool 20 mm above the drape
location; the actuators then drape it in a wave. Here the hover pose looks straight down the
mould normal at the ply's start point, with the tool's x axis along the ply's u axis (so the
ply frame and the tool frame agree: u = x, v = −y, the tool's z points into the mould). Its
height puts the cup nearest the mould at a chosen stroke; every cup's touchdown stroke reaches
its target r_mold exactly, and its preshape stroke is ``clearance`` shorter along its axis.
Cups without ply (no suction) follow only as far as the interlinks force them, and must stay
clear of the mould.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PlanningError
from .grid_model import GridModel
from .surface import MeshSurface
from .tool_kinematics import CupLayout, actuation_for

INACTIVE_CLEARANCE_M = 0.03  # a cup without ply stays this far above the mould


@dataclass
class Preshape:
    T_base_tcp: np.ndarray  # the hover pose
    touch: np.ndarray  # (N,) strokes with every active cup on its target [m]
    pre: np.ndarray  # (N,) preshape strokes [m]
    axes: np.ndarray  # (N, 3) actuator axes in the TCP frame (planned tilts)
    tilt: np.ndarray  # (N,) [rad]


def hover_frame(origin: np.ndarray, normal: np.ndarray, u_axis: np.ndarray) -> np.ndarray:
    """TCP frame at ``origin`` with z = −normal and x = the ply's u axis made perpendicular to it."""
    z = -normal / np.linalg.norm(normal)
    x = u_axis - u_axis.dot(z) * z
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, origin
    return T


def plan_preshape(
    surface: MeshSurface,
    layout: CupLayout,
    model: GridModel,
    active: np.ndarray,
    targets: np.ndarray,
    centre: np.ndarray,
    normal: np.ndarray,
    u_axis: np.ndarray,
    clearance_m: float,
    lowest_touch_stroke_m: float,
) -> Preshape:
    """Hover pose and strokes for cups ``active`` (N bool) with base-frame ``targets`` (A, 3)."""
    T = hover_frame(centre + normal * 0.3, normal, u_axis)
    for _ in range(3):  # the stroke depends almost linearly on the height: two corrections converge
        local = (targets - T[:3, 3]) @ T[:3, :3]
        strokes, _, _ = actuation_for(CupLayout(layout.positions[active], layout.pivot_length_m), local)
        T[:3, 3] += T[:3, 2] * (strokes.min() - lowest_touch_stroke_m)
    local = (targets - T[:3, 3]) @ T[:3, :3]
    sub = CupLayout(layout.positions[active], layout.pivot_length_m, layout.max_tilt_rad)
    strokes, axes_a, tilt_a = actuation_for(sub, local)
    n = model.size
    touch, axes, tilt = np.zeros(n), np.tile([0.0, 0.0, 1.0], (n, 1)), np.zeros(n)
    touch[active], axes[active], tilt[active] = strokes, axes_a, tilt_a
    worst = int(np.argmax(tilt))
    if tilt[worst] > layout.max_tilt_rad:
        raise PlanningError(
            f"preshape: {model.label(worst)} would tilt {np.degrees(tilt[worst]):.1f}° "
            f"(its joints allow {np.degrees(layout.max_tilt_rad):.0f}°)"
        )
    if touch[active].max() > model.stroke_m:
        i = int(np.flatnonzero(active)[np.argmax(touch[active])])
        raise PlanningError(
            f"preshape: {model.label(i)} needs a {touch[i] * 1000:.0f} mm stroke; the actuators have "
            f"{model.stroke_m * 1000:.0f} mm (the mould is too deep under this ply)"
        )
    pre = touch.copy()
    pre[active] -= clearance_m
    inactive = _follow_interlinks(model, active, touch, pre)
    room = _room_above_mould(surface, layout, T) - INACTIVE_CLEARANCE_M
    squeezed = np.flatnonzero(~active & (inactive > room))
    if squeezed.size:
        i = int(squeezed[0])
        raise PlanningError(
            f"preshape: {model.label(i)} (no ply) must extend {inactive[i] * 1000:.0f} mm to keep its "
            f"interlinks but would come within {INACTIVE_CLEARANCE_M * 1000:.0f} mm of the mould"
        )
    touch[~active] = pre[~active] = inactive[~active]
    return Preshape(T, touch, pre, axes, tilt)


def _follow_interlinks(model: GridModel, active: np.ndarray, touch: np.ndarray, pre: np.ndarray) -> np.ndarray:
    """The least strokes of cups without ply that keep every interlink for any stroke of the
    active cups between preshape and touchdown (relaxation to a fixed point)."""
    s = np.where(active, touch, 0.0)
    limit = model.max_stroke_difference_m
    a, b = model.neighbours[:, 0], model.neighbours[:, 1]
    for _ in range(model.rows + model.cols):
        need = np.zeros(model.size)
        np.maximum.at(need, a, s[b] - limit)
        np.maximum.at(need, b, s[a] - limit)
        new = np.where(active, touch, np.maximum(s, np.maximum(need, 0.0)))
        if np.allclose(new, s):
            break
        s = new
    return s


def _room_above_mould(surface: MeshSurface, layout: CupLayout, T: np.ndarray) -> np.ndarray:
    """How far each retracted cup can extend straight down before touching the mould [m] (inf: nothing below)."""
    origins = layout.positions @ T[:3, :3].T + T[:3, 3]
    return surface.height_along(origins, T[:3, 2])
