"""Mapping time: the flat ply onto the mould (kinematic fishnet) and every cup's target r_mold.

FlexDraper reports about 0.6 s for its fast ply model of a 10 × 8 gripper grid (non-optimised
MATLAB, "a conventional PC"). Here: the 1200 × 350 mm edge-panel ply, 0/90 and ±45, mapped with
a net at the cup pitch (110 mm: one node per cup, the paper's granularity) and with fine nets,
then the targets of the 40 of 12 × 10 cups whose pick points lie on the ply, interpolated from the net.

    .venv/bin/python bench/bench_mapping.py
"""

from __future__ import annotations

import math
import time

import numpy as np

from drapecell.core.draping.fishnet import net_for_outline
from drapecell.core.draping.planner import pick_points
from drapecell.core.draping.surface import MeshSurface
from drapecell.core.draping.tool_kinematics import CupLayout
from drapecell.core.geometry.examples import MOULDS
from drapecell.core.tools import SuctionGridSpec

OUTLINE = np.array([[-0.6, -0.175], [0.6, -0.175], [0.6, 0.175], [-0.6, 0.175]])
REPEATS = 3


def main() -> None:
    mesh = MOULDS["edge_panel"](0.006).mesh
    started = time.perf_counter()
    surface = MeshSurface(mesh)
    surface.project(np.zeros((1, 3)))
    print(f"edge panel mesh: {mesh.n_faces} triangles; closest-point scene built in {time.perf_counter() - started:.3f} s")
    layout = CupLayout(SuctionGridSpec("suction_grid").cup_positions())
    uv, active = pick_points(layout, OUTLINE, np.zeros(2), 0.01)
    print(f"cup grid 12 × 10 = {len(uv)} cups, {int(active.sum())} on the ply\n")
    print(f"{'fibres':>7} {'net cell':>9} {'nodes':>7} {'net [s]':>8} {'40 cups [ms]':>14} {'max shear':>10}")
    for angle in (0.0, 45.0):
        for d in (0.110, 0.055, 0.010, 0.005):
            times, cup_times = [], []
            for _ in range(REPEATS):
                t0 = time.perf_counter()
                net = net_for_outline(surface, OUTLINE, np.zeros(2), np.zeros(3), np.array([1.0, 0, 0]), math.radians(angle), d)
                t1 = time.perf_counter()
                net.map(uv[active], surface)
                t2 = time.perf_counter()
                times.append(t1 - t0)
                cup_times.append(t2 - t1)
            nodes = int(np.isfinite(net.nodes[..., 0]).sum())
            shear = math.degrees(np.nanmax(np.abs(net.cell_shear())))
            print(f"{angle:>6.0f}° {d * 1000:>7.0f}mm {nodes:>7} {min(times):>8.3f} {min(cup_times) * 1000:>14.2f} {shear:>9.2f}°")
    print("\nFlexDraper (Ellekilde et al. 2020, section 6.2): about 0.6 s for a 10 × 8 gripper grid (MATLAB).")


if __name__ == "__main__":
    main()
