"""A picture of a mould coloured by feature and by chosen tool, for people checking the choice.

Faces are projected orthographically and painted back to front into an image of their own
(matplotlib's 3D axes, or one polygon per face, take seconds for the hundreds of thousands of
triangles a CAD export has); edges are drawn over them as lines, since a sharp edge has no faces
of its own.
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


RASTER_PX = 700  # the painted image's longer side [pixels]; the panels show it a little smaller
SAMPLE_PX = 0.7  # faces are sampled this finely [pixels]; a pixel a face covers that no sample hit takes a neighbour's face


def _painted(xy: np.ndarray, faces: np.ndarray, order: np.ndarray, lo: np.ndarray, px: float, shape: tuple[int, int]) -> np.ndarray:
    """Per pixel (rows × columns, row 0 at the bottom), the face painted last there in ``order``
    (back to front), -1 where none: every face sampled on a lattice along its shortest side and
    the next, each sample landing in its pixel, the frontmost face's rank winning."""
    tri = (xy[faces] - lo) / px  # F × 3 × 2, in pixels
    side = np.linalg.norm(tri - np.roll(tri, -1, axis=1), axis=2)  # side k runs from corner k to k + 1
    k = np.argmin(side, axis=1)  # the corner the shortest side starts from is the lattice's origin
    rows = np.arange(len(tri))
    a = tri[rows, k]
    e1 = tri[rows, (k + 1) % 3] - a  # the shortest side
    e2 = tri[rows, (k + 2) % 3] - a
    n1 = np.maximum(np.ceil(np.linalg.norm(e1, axis=1) / SAMPLE_PX), 1).astype(np.int64)
    n2 = np.maximum(np.ceil(np.linalg.norm(e2, axis=1) / SAMPLE_PX), 1).astype(np.int64)
    # lattice points i/n1 e1 + j/n2 e2 with i/n1 + j/n2 <= 1: for each i, j runs to n2 (1 - i/n1)
    i_count = n1 + 1
    face_of_i = np.repeat(rows, i_count)
    i = np.arange(i_count.sum()) - np.repeat(np.cumsum(i_count) - i_count, i_count)
    j_count = np.floor(n2[face_of_i] * (1.0 - i / n1[face_of_i]) + 1e-9).astype(np.int64) + 1
    face_of_s = np.repeat(face_of_i, j_count)
    i_of_s = np.repeat(i, j_count)
    j_of_s = np.arange(j_count.sum()) - np.repeat(np.cumsum(j_count) - j_count, j_count)
    p = a[face_of_s] + (i_of_s / n1[face_of_s])[:, None] * e1[face_of_s] + (j_of_s / n2[face_of_s])[:, None] * e2[face_of_s]
    col = np.clip(p[:, 0].astype(np.int64), 0, shape[1] - 1)
    row = np.clip(p[:, 1].astype(np.int64), 0, shape[0] - 1)
    rank = np.empty(len(faces), np.int64)
    rank[order] = np.arange(len(faces))
    winner = np.full(shape[0] * shape[1], -1, np.int64)
    np.maximum.at(winner, row * shape[1] + col, rank[face_of_s])
    winner = winner.reshape(shape)
    # a pixel between samples of a face (the lattice is sheared) takes its neighbours' frontmost
    # face; the outline grows by a pixel
    padded = np.pad(winner, 1, constant_values=-1)
    around = np.max([padded[1 + dr : 1 + dr + shape[0], 1 + dc : 1 + dc + shape[1]] for dr in (-1, 0, 1) for dc in (-1, 0, 1)], axis=0)
    winner = np.where(winner >= 0, winner, around)
    return np.where(winner >= 0, order[np.maximum(winner, 0)], -1)


def _picture(mesh: Mesh) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[float, float, float, float]]:
    """The view both panels share: (screen x, screen y, face painted per pixel, shade per face, extent)."""
    sx, sy, view = _view(mesh)
    v = mesh.vertices
    xy = np.c_[v @ sx, v @ sy]
    order = np.argsort((v @ view)[mesh.faces].mean(axis=1))
    normals, _ = mesh.face_normals()
    light = view + 0.3 * sx
    light /= np.linalg.norm(light)
    shade = 0.45 + 0.55 * np.abs(normals @ light)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    px = float(max(hi - lo)) / RASTER_PX or 1.0
    shape = (int(np.ceil((hi[1] - lo[1]) / px)) + 1, int(np.ceil((hi[0] - lo[0]) / px)) + 1)
    face = _painted(xy, mesh.faces, order, lo, px, shape)
    return sx, sy, face, shade, (float(lo[0]), float(lo[0] + shape[1] * px), float(lo[1]), float(lo[1] + shape[0] * px))


def _panel(ax, picture, face_colours: np.ndarray, lines: list[tuple[np.ndarray, str]], title: str, legend: dict[str, str]) -> None:
    from matplotlib.colors import to_rgb
    from matplotlib.patches import Patch

    sx, sy, face, shade, extent = picture
    rgb = np.array([to_rgb(c) for c in face_colours]) * shade[:, None]
    image = np.ones((*face.shape, 4))
    image[..., 3] = 0.0  # transparent where no face
    image[face >= 0, :3] = rgb[face[face >= 0]]
    image[face >= 0, 3] = 1.0
    ax.imshow(image, origin="lower", extent=extent, interpolation="nearest")
    for line, colour in lines:
        ax.plot(line @ sx, line @ sy, color=colour, lw=2.5, solid_capstyle="round")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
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
    picture = _picture(mesh)
    _panel(
        axes[0],
        picture,
        f_col,
        f_lines,
        "features",
        {k.replace("_", "-") + (" edge" if k in ("outside", "inside") else ""): c for k, c in used_f.items()},
    )
    _panel(axes[1], picture, t_col, t_lines, "tool choice", {k.replace("_", " "): c for k, c in used_t.items()})
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
