"""Recorder for contact drapes: on each finished contact step (auto_drape, squeegee, roller, stamp)
it draws, into the run record, the mould seen from above twice — coloured by the tool face that
draped each feature, and by which of its samples the executed motion really covered — so the
record shows at a glance what the robot did with which tool and what is left (grey: not the
robot's). ``runs/<id>/step<i>_drape.png``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drapecell.api import hookimpl, percent

_run_dirs: dict[str, Path] = {}
_meshes: dict[str, object] = {}


@hookimpl
def drapecell_run_started(run_id: str, recipe, run_dir: str) -> None:
    _run_dirs[run_id] = Path(run_dir)
    _meshes[run_id] = recipe


def _mesh(run_id: str):
    """The recipe's mould in the base frame, loaded once per run (the result carries no mesh)."""
    value = _meshes.get(run_id)
    if value is None or hasattr(value, "vertices"):
        return value
    from drapecell.api import load_mould

    mould = load_mould(value)
    _meshes[run_id] = None if mould is None else mould.mesh
    return _meshes[run_id]


def triangle_faces(mesh, coverages: dict, faces_by_feature: dict[str, str]):
    """(face names, per triangle the index of the face that draped it (-1: not the robot's, -2: a
    feature no face was given), per triangle covered 1 / missed 0 / -1 not a target).

    A feature's triangles take its assigned face; where the feature was shared (a tray's floor:
    the stamp in its middle, the roller round it), each pressed part takes the face that pressed it."""
    from scipy.spatial import cKDTree

    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    names = sorted(
        {n for cov in coverages.values() for n in getattr(cov, "faces", ())}
        | {n for name in faces_by_feature.values() for n in name.split(" + ")}
    )
    by_face = np.full(len(f), -1, dtype=np.int64)
    covered = np.full(len(f), -1, dtype=np.int64)
    tree = cKDTree(v[f].mean(axis=1))
    for fid, cov in coverages.items():
        # samples of areas and fillets are their faces' centroids: match them back to triangles
        d, idx = tree.query(cov.samples.points)
        on = d < 1e-6
        assigned = faces_by_feature.get(fid)
        by_face[idx[on]] = names.index(assigned.split(" + ")[0]) if assigned else -2
        pressed_by = getattr(cov, "pressed_by", None)
        if pressed_by is not None:
            for k, name in enumerate(cov.faces):
                by_face[idx[on & (pressed_by == k)]] = names.index(name)
        covered[idx[on]] = cov.covered[on].astype(np.int64)
    return names, by_face, covered


def drape_picture(mesh, coverages: dict, faces_by_feature: dict[str, str], path: Path) -> None:
    """Two top views of ``mesh``: triangles coloured by draping face, and by covered / missed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.patches import Patch

    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    tris = v[f][:, :, :2]
    names, by_face, covered = triangle_faces(mesh, coverages, faces_by_feature)
    palette = plt.get_cmap("tab10")
    legend = [Patch(color=palette(i), label=n) for i, n in enumerate(names)]
    tool_colour = np.tile([0.85, 0.85, 0.85, 1.0], (len(f), 1))
    tool_colour[by_face == -2] = (0.5, 0.5, 0.5, 1.0)
    for k in range(len(names)):
        tool_colour[by_face == k] = palette(k)
    cover_colour = np.tile([0.85, 0.85, 0.85, 1.0], (len(f), 1))
    cover_colour[covered == 1] = (0.1, 0.7, 0.2, 1.0)
    cover_colour[covered == 0] = (0.85, 0.1, 0.1, 1.0)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.5))
    for ax, colours, title in ((axes[0], tool_colour, "draped by"), (axes[1], cover_colour, "covered (green) / missed (red)")):
        ax.add_collection(PolyCollection(tris, facecolors=colours, edgecolors="none"))
        ax.set_xlim(v[:, 0].min(), v[:, 0].max())
        ax.set_ylim(v[:, 1].min(), v[:, 1].max())
        ax.set_aspect("equal")
        ax.set_xlabel("base x [m]")
        ax.set_ylabel("base y [m]")
        ax.set_title(title)
    axes[0].legend(handles=legend + [Patch(color=(0.85, 0.85, 0.85), label="not the robot's")], loc="upper right", fontsize=8)
    fractions = ", ".join(f"{fid} {percent(c.fraction)}" for fid, c in coverages.items())
    fig.suptitle(f"coverage from the executed motion: {fractions}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@hookimpl
def drapecell_step_finished(run_id: str, index: int, skill: str, result) -> None:
    coverages = getattr(result, "coverages", None)
    out = _run_dirs.get(run_id)
    if not coverages or out is None:
        return
    mesh = _mesh(run_id)
    if mesh is None:
        return
    faces = {f["feature"]: f["tool"] for f in result.metrics.get("features", []) if f.get("tool")}
    drape_picture(mesh, coverages, faces, out / f"step{index}_drape.png")


@hookimpl
def drapecell_run_finished(run_id: str) -> None:
    _run_dirs.pop(run_id, None)
    _meshes.pop(run_id, None)
