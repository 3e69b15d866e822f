"""Feature-extraction time against triangle count, and how it grows.

Run: ``.venv/bin/python bench/bench_features.py``. Meshes are the edge panel and the tray at
spacings giving about 10k, 100k, 200k and 400k triangles; the goal is under 1 s at 200k triangles
on a 2-core machine. Each size is timed best of three after one warm-up run.
"""

from __future__ import annotations

import math
import time

import numpy as np

from drapecell.core.geometry.examples import MOULDS
from drapecell.core.geometry.features import extract_features

TARGETS = (10_000, 100_000, 200_000, 400_000)


def mesh_with_about(name: str, triangles: int):
    """Halve the spacing error until the mesh is within 10 % of the target count."""
    build = MOULDS[name]
    spacing = 0.01
    mesh = build(spacing).mesh
    for _ in range(6):
        spacing *= math.sqrt(mesh.n_faces / triangles)
        mesh = build(spacing).mesh
        if abs(mesh.n_faces - triangles) < 0.1 * triangles:
            break
    return mesh


def best_of(mesh, repeats: int = 3) -> float:
    extract_features(mesh)
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        extract_features(mesh)
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    for name in ("edge_panel", "tray"):
        sizes, secs = [], []
        print(f"{name}:")
        print(f"  {'triangles':>10s} {'seconds':>8s} {'us/tri':>7s}")
        for target in TARGETS:
            mesh = mesh_with_about(name, target)
            s = best_of(mesh)
            sizes.append(mesh.n_faces)
            secs.append(s)
            print(f"  {mesh.n_faces:10d} {s:8.3f} {1e6 * s / mesh.n_faces:7.2f}")
        slope = np.polyfit(np.log(sizes), np.log(secs), 1)[0]
        at200k = float(np.exp(np.interp(np.log(200_000), np.log(sizes), np.log(secs))))
        print(f"  growth: time ~ n^{slope:.2f}; at 200k triangles {at200k:.2f} s (goal < 1 s: {'met' if at200k < 1 else 'NOT met'})")


if __name__ == "__main__":
    main()
