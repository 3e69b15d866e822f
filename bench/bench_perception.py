"""Preprocessing time per 848 × 480 D455 frame on one core, beside open3d's own FPS of the same
cropped cloud. Goal: under 33 ms (30 fps). Run: ``.venv/bin/python bench/bench_perception.py``.

Model inference per step is not measured here yet: the motion models are not built.
"""

from __future__ import annotations

import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def best_of(fn, repeats: int) -> tuple[float, float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def main(points: int = 2048, repeats: int = 7) -> None:
    import open3d as o3d

    from drapecell.core.learning.demos import Surface, default_tools, demo_renderer, load_mould, mould_features, plan_demonstration
    from drapecell.core.perception.cloud import Box, rgbd_to_cloud, sample_cloud

    mesh = load_mould("tray")
    renderer = demo_renderer(mesh, seed=0)
    rng = np.random.default_rng(0)
    demo = plan_demonstration("tray", mould_features("tray")[2], Surface(mesh), default_tools(), rng, n_frames=30)
    frame = renderer.render([demo.tool.mesh.transformed(demo.T_world_flange[20])])
    box = Box.around(mesh.vertices)
    r = renderer

    def cloud():
        return rgbd_to_cloud(frame.depth, frame.color, r.depth_intrinsics, r.color_intrinsics, r.T_depth_color,
                             r.T_world_camera, r.depth_scale, box)[0]

    c_min, c_med, full = best_of(cloud, repeats)
    s_min, s_med, _ = best_of(lambda: sample_cloud(full, points, rng=rng), repeats)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(full[:, :3].astype(np.float64)))
    o_min, o_med, _ = best_of(lambda: pcd.farthest_point_down_sample(points), 3)
    print(f"frame {r.depth_intrinsics.width} x {r.depth_intrinsics.height}, cropped cloud {len(full)} points -> M = {points}")
    print(f"align + deproject + clean + crop : {1000 * c_min:7.1f} ms (median {1000 * c_med:.1f})")
    print(f"voxel (8 mm) + FPS               : {1000 * s_min:7.1f} ms (median {1000 * s_med:.1f})")
    print(f"preprocessing per frame          : {1000 * (c_min + s_min):7.1f} ms  (goal < 33 ms)")
    print(f"open3d farthest_point_down_sample: {1000 * o_min:7.1f} ms (median {1000 * o_med:.1f}) on the same cropped cloud")


if __name__ == "__main__":
    main()
