"""A mould with a sharp inside corner: a V trough, two flat walls rising at ``slope_deg`` [deg]
either side of a crease along y, as an ASCII PLY (metres, normals up towards the ply).

``python -m drapecell_spatula.mould corner.ply`` writes it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def write_corner_mould(
    path: Path, half_x_m: float = 0.06, half_y_m: float = 0.08, slope_deg: float = 30.0, spacing_m: float = 0.003
) -> Path:
    nx, ny = int(round(half_x_m / spacing_m)), int(round(half_y_m / spacing_m))
    xs, ys = np.linspace(-half_x_m, half_x_m, 2 * nx + 1), np.linspace(-half_y_m, half_y_m, 2 * ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    Z = np.abs(X) * np.tan(np.radians(slope_deg))  # the crease lies on a row of mesh edges (x = 0)
    vertices = np.c_[X.ravel(), Y.ravel(), Z.ravel()]
    idx = np.arange(len(vertices)).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.c_[a, b, c], np.c_[a, c, d]])
    lines = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces)}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    lines += [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"3 {i} {j} {k}" for i, j, k in faces]
    path = Path(path)
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    write_corner_mould(parser.parse_args().out)


if __name__ == "__main__":
    main()
