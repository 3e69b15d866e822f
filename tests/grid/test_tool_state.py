"""Tool-state estimation from a simulated scan of the grid from below: within 1 mm and 1° on
clean scans, degrading gracefully (no cup lost, errors growing with the noise) on noisy ones."""

from __future__ import annotations

import numpy as np

from drapecell.core.perception.grid_state import Camera, errors, estimate_cups, random_tool_state, simulate_scan
from drapecell.core.tools import SuctionGridSpec

NOMINAL = SuctionGridSpec("suction_grid").cup_positions()  # 12 × 10 cups, 110 mm pitch


def test_clean_scan_recovers_every_cup_within_1_mm_and_1_degree():
    positions, normals = random_tool_state(NOMINAL, seed=3)
    estimate = estimate_cups(simulate_scan(positions, normals), NOMINAL[:, :2], 0.110)
    position_error, normal_error = errors(estimate, positions, normals)
    assert len(position_error) == 120 and np.all(estimate.points > 1000)
    assert position_error.max() < 1e-3 and np.degrees(normal_error.max()) < 1.0
    # the estimate is of this state, not the nominal grid: the nominal is several mm off
    assert np.linalg.norm(NOMINAL - positions, axis=1).mean() > 5e-3


def test_noise_degrades_gracefully():
    cups = NOMINAL[[0, 5, 11, 54, 65, 108, 113, 119]]
    positions, normals = random_tool_state(cups, seed=4)
    worst = []
    for sigma in (0.0, 0.0005, 0.001, 0.002):
        points = simulate_scan(positions, normals, Camera(depth_noise_m=sigma), seed=7)
        p, n = errors(estimate_cups(points, cups[:, :2], 0.110, sigma), positions, normals)
        assert np.all(np.isfinite(p))
        worst.append((p.max(), np.degrees(n.max())))
    assert worst[-1][0] > worst[0][0] and worst[-1][1] > worst[0][1]  # noise does cost accuracy
    assert worst[2][0] < 1.5e-3 and worst[2][1] < 2.0  # 1 mm depth noise: still about a millimetre
    assert worst[3][0] < 4e-3 and worst[3][1] < 5.0  # 2 mm: worse, not broken
