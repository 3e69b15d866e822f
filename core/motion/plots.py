"""Pictures of a planned (or recorded) trajectory for `drapecell plan` and run records.

Per trajectory, three PNGs, each answering one question a person asks before letting the arm move:
are the joints inside their limits (q, dq, ddq, jerk against the limits), is the tool slow enough
(TCP speed against its cap), and does the tool go where it should (the TCP path in 3D, over the
mould if given). A step of hundreds of strokes gets one summary picture instead
(``plot_step_summary``): every TCP path over the mould from above and from the side, and each
trajectory's peak use of its joint and TCP-speed limits — drawing three pictures per stroke cost
far more than planning the strokes. matplotlib's Agg backend is used explicitly, so this works
without a display.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .kinematics import BatchKinematics
from .trajectory import Trajectory


def _figure(rows: int, cols: int = 1, **kwargs):
    from matplotlib.figure import Figure

    figure = Figure(**kwargs)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure)
    return figure


def plot_joints(traj: Trajectory, path: Path) -> Path:
    """q, dq, ddq and finite-difference jerk against time, each joint's limits dashed in its colour."""
    figure = _figure(4, figsize=(10, 11), layout="constrained")
    axes = figure.subplots(4, 1, sharex=True)
    t = traj.times
    limits = traj.limits
    jerk = traj.jerk()
    series = [
        ("position [rad]", traj.q, t, (limits.lower, limits.upper)),
        ("velocity [rad/s]", traj.dq, t, (-limits.max_velocity, limits.max_velocity)),
        ("acceleration [rad/s²]", traj.ddq, t, (-limits.max_acceleration, limits.max_acceleration)),
        ("jerk [rad/s³]", jerk, 0.5 * (t[:-1] + t[1:]) if len(t) > 1 else t[:0], (-limits.max_jerk, limits.max_jerk)),
    ]
    colours = [f"C{j}" for j in range(len(traj.joint_names))]
    for ax, (label, values, times, (low, high)) in zip(axes, series):
        for j, name in enumerate(traj.joint_names):
            ax.plot(times, values[:, j], color=colours[j % 10], lw=1.0, label=name)
            if label.startswith("position"):
                # joint ranges of ±2π would flatten the curves; show a limit only when it is near
                span = values[:, j].max() - values[:, j].min() if len(values) else 0.0
                for bound in (low[j], high[j]):
                    if len(values) and min(abs(bound - values[:, j].max()), abs(bound - values[:, j].min())) < 2 * span + 0.1:
                        ax.axhline(bound, color=colours[j % 10], ls="--", lw=0.8)
            else:
                ax.axhline(high[j], color=colours[j % 10], ls="--", lw=0.8)
                ax.axhline(low[j], color=colours[j % 10], ls="--", lw=0.8)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[-1].set_xlabel("time [s]")
    figure.suptitle(f"joint profiles (dashed: limits), {traj.duration:.2f} s at dt = {traj.dt * 1000:.1f} ms")
    figure.savefig(path, dpi=100)
    return path


def plot_tcp_speed(speed: np.ndarray, traj: Trajectory, limit: float | np.ndarray | None, path: Path) -> Path:
    """TCP speed (finite differences of the TCP position) against its cap."""
    figure = _figure(1, figsize=(10, 4), layout="constrained")
    ax = figure.subplots()
    t = traj.times[1:]
    ax.plot(t, speed, lw=1.0, label="TCP speed")
    if limit is not None:
        cap = np.broadcast_to(np.asarray(limit, dtype=float), (traj.samples,))
        ax.plot(t, np.maximum(cap[:-1], cap[1:]), "r--", lw=1.0, label="limit")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("speed [m/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right")
    figure.savefig(path, dpi=100)
    return path


def plot_tcp_path(
    positions: np.ndarray,
    speed: np.ndarray,
    path: Path,
    *,
    reference: np.ndarray | None = None,
    mould_vertices: np.ndarray | None = None,
    mould_triangles: np.ndarray | None = None,
) -> Path:
    """The TCP path in 3D coloured by speed, with the reference path and the mould surface if given."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    figure = _figure(1, figsize=(8, 7), layout="constrained")
    ax = figure.add_subplot(projection="3d")
    points = [positions]
    if mould_vertices is not None and mould_triangles is not None:
        vertices = np.asarray(mould_vertices, dtype=float)
        triangles = np.asarray(mould_triangles, dtype=int)
        ax.add_collection3d(Poly3DCollection(vertices[triangles], facecolor="0.8", edgecolor="0.6", lw=0.1, alpha=0.5))
        points.append(vertices)
    if reference is not None:
        ax.plot(*np.asarray(reference).T, color="k", ls="--", lw=0.8, label="reference path")
        points.append(np.asarray(reference))
    colour = np.concatenate([speed[:1], speed]) if len(speed) else np.zeros(len(positions))
    scatter = ax.scatter(*positions.T, c=colour, s=2, cmap="viridis", label="TCP")
    figure.colorbar(scatter, ax=ax, shrink=0.6, label="TCP speed [m/s]")
    everything = np.vstack(points)
    centre = 0.5 * (everything.max(axis=0) + everything.min(axis=0))
    half = 0.5 * max(float(np.max(everything.max(axis=0) - everything.min(axis=0))), 1e-3)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left")
    figure.savefig(path, dpi=100)
    return path


def write_motion_plots(
    out_dir: Path | str,
    traj: Trajectory,
    *,
    robot=None,
    tcp_speed_limit: float | np.ndarray | None = None,
    reference_path: np.ndarray | None = None,
    mould_vertices: np.ndarray | None = None,
    mould_triangles: np.ndarray | None = None,
    T_base_world: np.ndarray | None = None,
    prefix: str = "",
) -> list[Path]:
    """Write ``joints.png`` (always) and, with a robot model, ``tcp_speed.png`` and ``tcp_path.png``.

    Args:
        out_dir: folder to write into (created if missing).
        robot: the arm with its tool, to compute the TCP; without it only the joint picture is made.
        reference_path: the geometric path (M × 3 or M × 4 × 4) in ``base``, drawn dashed.
        mould_vertices, mould_triangles: the mould mesh (V × 3 in ``world``, T × 3 indices).
        T_base_world: maps the mould from ``world`` into ``base`` (identity when they coincide).
        prefix: file name prefix (e.g. the step name) so several strokes share one folder.

    Returns:
        The paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [plot_joints(traj, out / f"{prefix}joints.png")]
    if robot is None:
        return written
    positions = BatchKinematics(robot).tcp_positions(traj.q)
    speed = np.linalg.norm(np.diff(positions, axis=0), axis=1) / traj.dt
    written.append(plot_tcp_speed(speed, traj, tcp_speed_limit, out / f"{prefix}tcp_speed.png"))
    reference = None
    if reference_path is not None:
        reference = np.asarray(reference_path, dtype=float)
        reference = reference[:, :3, 3] if reference.ndim == 3 else reference
    vertices = None
    if mould_vertices is not None:
        vertices = np.asarray(mould_vertices, dtype=float)
        if T_base_world is not None:
            vertices = vertices @ np.asarray(T_base_world)[:3, :3].T + np.asarray(T_base_world)[:3, 3]
    written.append(
        plot_tcp_path(
            positions, speed, out / f"{prefix}tcp_path.png", reference=reference, mould_vertices=vertices, mould_triangles=mould_triangles
        )
    )
    return written


def limit_use(traj: Trajectory) -> dict[str, float]:
    """The trajectory's peak |dq|, |ddq| and |jerk| as fractions of its declared limits (1 = at the limit)."""
    limits = traj.limits
    use = {
        "velocity": float(np.max(np.abs(traj.dq) / limits.max_velocity, initial=0.0)),
        "acceleration": float(np.max(np.abs(traj.ddq) / limits.max_acceleration, initial=0.0)),
    }
    use["jerk"] = float(np.max(np.abs(traj.jerk()) / limits.max_jerk, initial=0.0)) if traj.samples > 1 else 0.0
    return use


def plot_step_summary(
    path: Path,
    title: str,
    trajectories: list[Trajectory],
    tcp_positions: list[np.ndarray],
    speed_caps: list[float | np.ndarray | None],
    *,
    references: list[np.ndarray | None] | None = None,
    mould_vertices: np.ndarray | None = None,
    mould_triangles: np.ndarray | None = None,
) -> Path:
    """One picture of a whole step: TCP paths over the mould (top and side view, one colour per
    trajectory in planned order, reference paths dashed) and, per trajectory, its peak use of the
    joint limits and of its TCP-speed cap (a value over 1 breaks a limit).

    Args:
        tcp_positions: per trajectory, its TCP positions in ``base`` (K × 3) [m].
        speed_caps: per trajectory, its TCP speed cap (scalar or per sample) [m/s], or None.
        references: per trajectory, its reference path (M × 3 or M × 4 × 4) or None.
        mould_vertices, mould_triangles: the mould in ``base`` (V × 3 [m], T × 3 indices).
    """
    from matplotlib import colormaps

    figure = _figure(2, 2, figsize=(13, 10), layout="constrained")
    (top, side), (joints, speed) = figure.subplots(2, 2)
    n = len(trajectories)
    colours = colormaps["viridis"](np.linspace(0.0, 1.0, max(n, 2)))
    if mould_vertices is not None and mould_triangles is not None:
        v = np.asarray(mould_vertices, dtype=float)
        f = np.asarray(mould_triangles, dtype=int)
        top.tripcolor(v[:, 0], v[:, 1], f, facecolors=np.zeros(len(f)), cmap="Greys", alpha=0.15, edgecolors="none")
        side.scatter(v[:, 0], v[:, 2], s=0.3, color="0.75")
    peaks = np.zeros(n)
    for k, (traj, positions) in enumerate(zip(trajectories, tcp_positions)):
        top.plot(positions[:, 0], positions[:, 1], color=colours[k], lw=0.6)
        side.plot(positions[:, 0], positions[:, 2], color=colours[k], lw=0.6)
        reference = (references or [None] * n)[k]
        if reference is not None:
            reference = np.asarray(reference, dtype=float)
            reference = reference[:, :3, 3] if reference.ndim == 3 else reference
            top.plot(reference[:, 0], reference[:, 1], color="k", ls="--", lw=0.3)
        v = np.linalg.norm(np.diff(positions, axis=0), axis=1) / traj.dt if len(positions) > 1 else np.zeros(0)
        cap = speed_caps[k]
        if cap is not None and len(v):
            c = np.broadcast_to(np.asarray(cap, dtype=float), (traj.samples,))
            peaks[k] = float(np.max(v / np.maximum(np.maximum(c[:-1], c[1:]), 1e-9)))
        else:
            peaks[k] = np.nan
    for ax, (a, b) in ((top, ("x", "y")), (side, ("x", "z"))):
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(f"{a} [m]")
        ax.set_ylabel(f"{b} [m]")
        ax.grid(True, alpha=0.3)
    top.set_title(f"TCP paths from above ({n} trajectories; colour = order, dashed: reference)")
    side.set_title("TCP paths from the side")
    index = np.arange(n)
    uses = [limit_use(t) for t in trajectories]
    for name, marker in (("velocity", "o"), ("acceleration", "s"), ("jerk", "^")):
        joints.plot(index, [u[name] for u in uses], marker, ms=3, label=name)
    joints.axhline(1.0, color="r", ls="--", lw=0.8)
    top_use = max([max(u.values()) for u in uses], default=1.0)
    joints.set_ylim(0.0, max(1.1, 1.05 * top_use))
    joints.ticklabel_format(axis="y", useOffset=False)
    joints.set_title("peak joint use per trajectory (fraction of its declared limits)")
    joints.set_xlabel("trajectory")
    joints.legend(loc="upper right", fontsize=8)
    joints.grid(True, alpha=0.3)
    speed.plot(index, peaks, "o", ms=3, color="C3", label="peak TCP speed / cap")
    speed.axhline(1.0, color="r", ls="--", lw=0.8)
    speed.set_ylim(0.0, max(1.1, 1.05 * float(np.nanmax(peaks, initial=0.0)) if n and np.isfinite(peaks).any() else 1.1))
    twin = speed.twinx()
    twin.bar(index, [t.duration for t in trajectories], color="0.6", alpha=0.4, width=0.8)
    twin.set_ylabel("duration [s]")
    speed.set_zorder(twin.get_zorder() + 1)
    speed.patch.set_visible(False)
    speed.set_title("TCP speed against its cap, and duration, per trajectory")
    speed.set_xlabel("trajectory")
    speed.grid(True, alpha=0.3)
    total = sum(t.duration for t in trajectories)
    figure.suptitle(f"{title}: {n} trajectories, {total:.1f} s of motion")
    figure.savefig(path, dpi=90)
    return path
