"""A picture of a mould coloured by feature and by chosen tool, for people checking the choice.

Faces are projected orthographically and painted back to front (matplotlib's 3D axes are far
slower for tens of thousands of triangles); edges are drawn over them as lines, since a sharp
edge has no faces of its own.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .features import Features
from .mesh import Mesh

FEATURE_COLOURS = {
    "outside": "#d62728",
    "inside": "#1f77b4",
    "flat": "#9bd18b",
    "single_curved": "#2ca02c",
    "double_curved": "#ff9f1c",
    "none": "#cccccc",
}
TOOL_COLOURS = {
    "squeegee": "#d62728",
    "roller": "#1f77b4",
    "stamp": "#2ca02c",
    "suction_grid": "#9467bd",
    "human": "#ff7f0e",
    "none": "#cccccc",
}


def _view(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A camera looking down the mould's mean normal, tilted 35° about its long axis."""
    normals, areas = mesh.face_normals()
    up = (normals * areas[:, None]).sum(axis=0)
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 1e-12 else np.array([0.0, 0.0, 1.0])
    c = mesh.vertices - mesh.vertices.mean(axis=0)
    c = c - np.outer(c @ up, up)
    _, _, vt = np.linalg.svd(c[:: max(1, len(c) // 5000)], full_matrices=False)
    long = vt[0] - (vt[0] @ up) * up
    long /= np.linalg.norm(long)
    side = np.cross(up, long)
    tilt = np.radians(35.0)
    view = np.cos(tilt) * up - np.sin(tilt) * side  # towards the camera
    screen_y = np.cross(view, long)
    return long, screen_y, view


def _panel(ax, mesh: Mesh, face_colours: np.ndarray, lines: list[tuple[np.ndarray, str]], title: str, legend: dict[str, str]) -> None:
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Patch

    sx, sy, view = _view(mesh)
    v = mesh.vertices
    xy = np.c_[v @ sx, v @ sy]
    depth = (v @ view)[mesh.faces].mean(axis=1)
    order = np.argsort(depth)
    normals, _ = mesh.face_normals()
    light = view + 0.3 * sx
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.abs(normals @ light)
    rgb = np.array([to_rgb(c) for c in face_colours]) * shade[:, None]
    polys = xy[mesh.faces[order]]
    ax.add_collection(PolyCollection(polys, facecolors=rgb[order], edgecolors="none", antialiased=False))
    for line, colour in lines:
        ax.plot(line @ sx, line @ sy, color=colour, lw=2.5, solid_capstyle="round")
    ax.set_xlim(xy[:, 0].min(), xy[:, 0].max())
    ax.set_ylim(xy[:, 1].min(), xy[:, 1].max())
    ax.set_aspect("equal")
    ax.set_axis_off()
    ax.set_title(title)
    ax.legend(
        handles=[Patch(color=c, label=k) for k, c in legend.items()],
        loc="lower center",
        ncol=3,
        fontsize=8,
        bbox_to_anchor=(0.5, -0.18),
        frameon=False,
    )


def render(mesh: Mesh, features: Features, tool_kind_of: dict[str, str], path: Path, title: str) -> None:
    """Write a PNG: left, the mould coloured by feature; right, by the tool chosen for it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    feats = features.all()
    kinds = np.array([f.kind for f in feats] + ["none"])
    tools = np.array([tool_kind_of.get(f.id, "none") for f in feats] + ["none"])
    label = np.where(features.face_label >= 0, features.face_label, len(feats))
    f_col = np.array([FEATURE_COLOURS[k] for k in kinds])[label]
    t_col = np.array([TOOL_COLOURS[k] for k in tools])[label]
    f_lines = [(p, FEATURE_COLOURS[e.kind]) for e in features.edges for p in e.polylines]
    t_lines = [(p, TOOL_COLOURS[tool_kind_of.get(e.id, "none")]) for e in features.edges for p in e.polylines]
    used_f = {k: FEATURE_COLOURS[k] for k in FEATURE_COLOURS if k in set(kinds[:-1])}
    used_t = {k: TOOL_COLOURS[k] for k in TOOL_COLOURS if k in set(tools[:-1])}
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.5), dpi=110)
    _panel(
        axes[0],
        mesh,
        f_col,
        f_lines,
        "features",
        {k.replace("_", "-") + (" edge" if k in ("outside", "inside") else ""): c for k, c in used_f.items()},
    )
    _panel(axes[1], mesh, t_col, t_lines, "tool choice", {k.replace("_", " "): c for k, c in used_t.items()})
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
