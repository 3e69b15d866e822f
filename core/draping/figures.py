"""Pictures of a grid drape: the wave sequence coloured by touchdown time (like FlexDraper's
Fig. 12) and the ply's shear map from the fibre net."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def wave_picture(design, path: Path) -> Path:
    """Cups in the tool plane: touchdown time (active cups), grey without ply, the ply outline."""
    plt = _pyplot()
    xy = design.layout.positions[:, :2]
    active = design.active
    times = design.land_sample * design.grid[1].dt if len(design.land_sample) else design.wave.touchdown_s
    outline = (design.request.outline - design.request.start_on_ply) * np.array([1.0, -1.0])
    fig, ax = plt.subplots(figsize=(9, 6))
    ax.scatter(xy[~active, 0], xy[~active, 1], s=160, c="lightgrey", edgecolors="grey", label="no ply (valve closed)")
    sc = ax.scatter(xy[active, 0], xy[active, 1], s=220, c=times, cmap="viridis_r", edgecolors="k")
    first = np.flatnonzero(active)[design.wave.first_cup]
    ax.scatter(*xy[first], marker="*", s=400, c="red", label="first contact")
    ax.plot(*np.vstack([outline, outline[:1]]).T, color="purple", lw=2, label="ply outline")
    fig.colorbar(sc, ax=ax, label="touchdown time in the wave [s]")
    title = f"{design.wave.strategy} wave, fibres at {math.degrees(design.request.fibre_angle_rad):.0f}°"
    if design.wave.front_angle_rad is not None:
        title += f", front at {math.degrees(design.wave.front_angle_rad):.0f}°"
    ax.set(title=title, xlabel="tool x [m]", ylabel="tool y [m]", aspect="equal")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def shear_picture(design, path: Path) -> Path:
    """Shear of every net cell on the ply, in the ply plane, against the locking angle."""
    plt = _pyplot()
    net, outline = design.net, design.request.outline
    shear = net.cell_shear()
    ni, nj = shear.shape
    ii, jj = np.meshgrid(np.arange(ni) - net.i0 + 0.5, np.arange(nj) - net.j0 + 0.5, indexing="ij")
    c, s = math.cos(net.fibre_angle_rad), math.sin(net.fibre_angle_rad)
    uv = net.q0 + net.d * (ii[..., None] * np.array([c, s]) + jj[..., None] * np.array([-s, c]))
    from .fishnet import inside_polygon

    on = inside_polygon(uv.reshape(-1, 2), outline).reshape(ni, nj) & np.isfinite(shear)
    fig, ax = plt.subplots(figsize=(10, 4))
    sc = ax.scatter(uv[on][:, 0], uv[on][:, 1], c=np.degrees(shear[on]), s=4, cmap="coolwarm", marker="s")
    ax.plot(*np.vstack([outline, outline[:1]]).T, color="k", lw=1)
    fig.colorbar(sc, ax=ax, label="shear [°]")
    ax.set(
        title=f"shear map: max |shear| {np.degrees(np.abs(shear[on]).max()):.2f}° "
        f"(locking angle {math.degrees(design.request.locking_angle_rad):.0f}°)",
        xlabel="ply u [m]",
        ylabel="ply v [m]",
        aspect="equal",
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
