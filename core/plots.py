"""Pictures for run records: what the arm did, joint by joint, beside what was planned.

Executed acceleration and jerk are finite differences of the drivers' state stream (sender
clock), so they show what really happened, noise included; planned curves are exact samples.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .motion.trajectory import Trajectory


def _figure_module():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def percent(fraction: float, digits: int = 1) -> str:
    """A share as a percentage for a picture, which never rounds a shortfall away: rounded to
    ``digits`` decimals unless that would read 100 % for less than all (or 0 % for more than
    nothing); then rounded down (up) with as many more decimals as it takes (0.9989 → "99.9 %",
    0.99996 → "99.99 %", 1.0 → "100 %")."""
    import math

    value = 100.0 * float(fraction)
    if not math.isfinite(value):
        return f"{value} %"
    if value >= 100.0:
        return "100 %" if value == 100.0 else f"{value:.{digits}f} %"
    d = digits
    shown = round(value, d)
    while (shown >= 100.0 or (shown <= 0.0 < value)) and d < 12:
        d += 1
        scale = 10.0**d
        shown = math.floor(value * scale) / scale if value > 50.0 else math.ceil(value * scale) / scale
    return f"{shown:.{d}f} %"


def derivatives(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """d/dt of each column of ``x`` sampled at (possibly uneven) times ``t``."""
    if len(t) < 3:
        return np.zeros_like(x)
    return np.gradient(x, t, axis=0)


def plot_joint_motion(
    path: Path,
    joint_names: tuple[str, ...],
    planned: list[Trajectory],
    executed: dict[str, np.ndarray] | None,
    title: str,
    state_period_s: float,
) -> Path:
    """Four rows (position, velocity, acceleration, jerk), one colour per joint; solid = executed,
    dotted = planned, each planned trajectory placed where the arm started executing it.

    Executed samples are timed by their sequence number × the driver's state period (the
    driver's own control clock) rather than the sender's wall clock, whose thread-wakeup jitter
    would show up as spikes in differentiated acceleration and jerk.
    """
    plt = _figure_module()
    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    labels = ["position [rad]", "velocity [rad/s]", "acceleration [rad/s²]", "jerk [rad/s³]"]
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    starts: dict[str, float] = {}
    if executed is not None:
        t = (executed["seq"] - executed["seq"][0]) * state_period_s
        for time_s, trajectory_id in zip(t, executed["trajectory_id"]):
            if trajectory_id and trajectory_id not in starts:
                starts[str(trajectory_id)] = float(time_s)
        q, dq = executed["q"], executed["dq"]
        ddq = derivatives(t, dq)
        dddq = derivatives(t, ddq)
        for j, name in enumerate(joint_names):
            c = colours[j % len(colours)]
            for row, series in enumerate((q, dq, ddq, dddq)):
                axes[row].plot(t, series[:, j], color=c, lw=1.2, label=name if row == 0 else None)
    # every planned trajectory in one line per joint and row, trajectories apart by a NaN gap: a
    # whole mould's plan is hundreds of trajectories, and one plot call each took seconds to draw
    offset = 0.0
    pieces: list[tuple[np.ndarray, tuple[np.ndarray, ...]]] = []
    for traj in planned:
        offset = starts.get(traj.id, offset)
        tp = traj.times + offset
        series = (traj.q, traj.dq, traj.ddq, np.vstack([traj.jerk(), traj.jerk()[-1:]]) if traj.samples > 1 else traj.ddq * 0)
        pieces.append((tp, series))
        offset = tp[-1]
    if pieces:
        gap_t = np.full(1, np.nan)
        t_all = np.concatenate([part for tp, _ in pieces for part in (tp, gap_t)])
        for row in range(4):
            gap = np.full((1, len(joint_names)), np.nan)
            values = np.concatenate([part for _, series in pieces for part in (series[row], gap)])
            for j in range(len(joint_names)):
                axes[row].plot(t_all, values[:, j], color=colours[j % len(colours)], lw=0.8, ls=":")
    for ax, label in zip(axes, labels):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]   (solid: executed, from the driver's state stream; dotted: planned)")
    fig.suptitle(title)
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path
