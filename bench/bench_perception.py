"""Perception on one core: preprocessing per 848 × 480 D455 frame, model inference per step, and
the ArUco pose error against the truth.

Run: ``.venv/bin/python bench/bench_perception.py`` (about a minute; ``--skip-models``,
``--skip-aruco`` shorten it). Everything runs on one thread (numpy/BLAS and torch).

1. Preprocessing (``rgbd_to_cloud`` then ``sample_cloud``, as the dataset builder calls them) of
   every frame of a rendered 30-frame tray demonstration, at M = 2048 and 512: median and p90,
   wall clock and this thread's CPU time (the machine may be shared: CPU time is what one core
   spends). Goal: under 33 ms (30 fps). Beside it, in the same run, on the same cropped clouds:
   open3d's ``farthest_point_down_sample`` and the plain O(N·M) FPS loop, with the ratios.
2. On the largest cropped clouds: CPU time and coverage radius (the largest distance from a
   cloud point to its nearest sample: how far a sample is from exact FPS of the whole cloud,
   which minimises it greedily) of the default voxel (8 mm) + FPS, exact FPS of the whole
   cloud, open3d's FPS, and the fast and plain FPS on the same thinned cloud.
3. Model inference per step at M = 2048 (one window of 4 frames, batch 1, ``inference_mode``)
   for each extractor and the mould variant, untrained weights (the cost does not depend on
   them), beside one k-nearest-neighbour query of 2048 points (``cdist`` + ``topk``, k = 16) and
   the identity predictor, timed in the same run.
4. ArUco: tool pose error (flange position [mm], rotation [°]) against the truth over marker
   tilts 0–60° and three distances, from the corners alone and with the aligned depth image.
"""

from __future__ import annotations

import os
import sys
import time

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np

GOAL_S = 1.0 / 30.0


def timed(fn, repeats: int):
    """(wall times, CPU times, last result) of ``repeats`` calls."""
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        w, c = time.perf_counter(), time.thread_time()
        out = fn()
        cpu.append(time.thread_time() - c)
        wall.append(time.perf_counter() - w)
    return np.asarray(wall), np.asarray(cpu), out


def ms(a: np.ndarray) -> str:
    return f"{1000 * np.median(a):6.1f} / {1000 * np.percentile(a, 90):6.1f}"


def coverage_m(xyz: np.ndarray, sample: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    return float(cKDTree(sample).query(xyz)[0].max())


def preprocessing(frames_n: int = 30) -> dict:
    import open3d as o3d

    from drapecell.core.learning.demos import Surface, default_tools, demo_renderer, load_mould, mould_features, plan_demonstration
    from drapecell.core.perception.cloud import Box, _fps_loop, farthest_point_sample, rgbd_to_cloud, sample_cloud, voxel_thin

    mesh = load_mould("tray")
    r = demo_renderer(mesh, seed=0)
    rng = np.random.default_rng(0)
    demo = plan_demonstration("tray", mould_features("tray")[2], Surface(mesh), default_tools(), rng, n_frames=frames_n)
    frames = [r.render([demo.tool.mesh.transformed(T)]) for T in demo.T_world_flange]
    box = Box.around(mesh.vertices)
    di = r.depth_intrinsics
    print(
        f"1. preprocessing, {len(frames)} rendered frames {di.width} x {di.height} (tray, tool moving); "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )

    def cloud(f):
        return rgbd_to_cloud(f.depth, f.color, di, r.color_intrinsics, r.T_depth_color, r.T_world_camera, r.depth_scale, box, f.label)

    clouds, c_wall, c_cpu = [], [], []
    for f in frames:
        cloud(f)  # warm caches: every frame is timed on its second pass
        w, c, (pts, _) = timed(lambda f=f: cloud(f), 1)
        clouds.append(pts)
        c_wall.append(w[0])
        c_cpu.append(c[0])
    c_wall, c_cpu = np.asarray(c_wall), np.asarray(c_cpu)
    sizes = np.array([len(c) for c in clouds])
    print(f"   cropped clouds: {int(np.median(sizes))} points (median), {sizes.min()}-{sizes.max()}")
    print(f"   {'step':44s} {'wall ms median / p90':>21s} {'CPU ms median / p90':>21s}")
    print(f"   {'align + deproject + clean + crop':44s} {ms(c_wall):>21s} {ms(c_cpu):>21s}")
    result = {}
    for m in (2048, 512):
        s_wall, s_cpu = [], []
        for i, pts in enumerate(clouds):
            w, c, _ = timed(lambda pts=pts, i=i, m=m: sample_cloud(pts, m, rng=np.random.default_rng(i)), 1)
            s_wall.append(w[0])
            s_cpu.append(c[0])
        s_wall, s_cpu = np.asarray(s_wall), np.asarray(s_cpu)
        tot_wall, tot_cpu = c_wall + s_wall, c_cpu + s_cpu
        print(f"   {f'voxel (8 mm) + exact FPS to M = {m}':44s} {ms(s_wall):>21s} {ms(s_cpu):>21s}")
        verdict = "met" if np.median(tot_cpu) < GOAL_S else "NOT met"
        print(f"   {f'preprocessing per frame, M = {m}':44s} {ms(tot_wall):>21s} {ms(tot_cpu):>21s}   goal < 33 ms (CPU median): {verdict}")
        result[m] = (tot_wall, tot_cpu)

    # the same cropped clouds (a few, the larger ones), other samplers, in the same run
    pick = np.argsort(sizes)[-5:]
    print(
        f"\n2. samplers on the {len(pick)} largest cropped clouds ({sizes[pick].min()}-{sizes[pick].max()} points), "
        "medians; coverage radius = largest distance from a cloud point to its nearest sample:"
    )
    for m in (2048, 512):
        rows = {
            k: ([], [])
            for k in (
                "voxel 8 mm + exact FPS (ours, default)",
                "exact FPS of the whole cloud (ours)",
                "open3d farthest_point_down_sample",
                "  FPS alone on the thinned cloud (ours)",
                "  plain FPS loop, same thinned cloud",
            )
        }
        same = True
        for i in pick:
            pts = clouds[i]
            xyz = pts[:, :3]
            thin = xyz[voxel_thin(xyz, 0.008)]
            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz.astype(np.float64)))
            runs = [
                lambda pts=pts, m=m: sample_cloud(pts, m, rng=np.random.default_rng(1))[0][:, :3],
                lambda xyz=xyz, m=m: xyz[farthest_point_sample(xyz, m, 0)],
                lambda pcd=pcd, m=m: np.asarray(pcd.farthest_point_down_sample(m).points),
                lambda thin=thin, m=m: thin[farthest_point_sample(thin, m, 0)],
                lambda thin=thin, m=m: thin[_fps_loop(thin, m, 0)],
            ]
            outs = []
            for (times, covers), fn, reps in zip(rows.values(), runs, (3, 1, 1, 3, 1)):
                _, c, sample = timed(fn, reps)
                times.append(np.median(c))
                covers.append(coverage_m(xyz, sample))
                outs.append(sample)
            same &= bool(np.array_equal(outs[3], outs[4]))
        base = float(np.median(rows["voxel 8 mm + exact FPS (ours, default)"][0]))
        print(f"   M = {m}: {'sampler':40s} {'CPU ms':>8s} {'x ours':>7s} {'coverage radius mm':>19s}")
        for name, (times, covers) in rows.items():
            tm = float(np.median(times))
            print(f"   {'':8s} {name:40s} {1000 * tm:8.1f} {tm / base:7.1f} {1000 * float(np.median(covers)):19.1f}")
        print(f"   {'':8s} fast and plain FPS indices {'identical' if same else 'DIFFERENT'}")
    return result


def inference(points: int = 2048, repeats: int = 5) -> None:
    import torch

    from drapecell.core.learning.models import FRAMES, ModelConfig, build_model
    from drapecell.core.learning.models.common import knn

    torch.set_num_threads(1)
    gen = torch.Generator().manual_seed(0)
    frames = torch.rand(1, FRAMES, points, 6, generator=gen) * torch.tensor([0.6, 0.4, 0.3, 1.0, 1.0, 1.0])
    mould = torch.rand(1, points, 6, generator=gen) * torch.tensor([0.6, 0.4, 0.05, 1.0, 1.0, 1.0])
    print(
        f"\n3. model inference per step, M = {points}, batch 1, {FRAMES} frames, torch {torch.__version__}, "
        f"{torch.get_num_threads()} thread, inference_mode; median of {repeats}"
    )

    def run(fn) -> tuple[np.ndarray, np.ndarray]:
        with torch.inference_mode():
            fn()
            w, c, _ = timed(fn, repeats)
        return w, c

    xyz = frames[0, -1:, :, :3]
    _, base = run(lambda: knn(xyz, xyz, 16))
    _, ident = run(lambda: torch.zeros_like(frames[:, -1, :, :3]))
    base_ms = 1000 * float(np.median(base))
    print(f"   {'method':28s} {'CPU ms':>8s} {'x one kNN':>10s}")
    print(
        f"   {'identity (zero motion)':28s} {1000 * float(np.median(ident)):8.3f} {float(np.median(ident)) / float(np.median(base)):10.3f}"
    )
    print(f"   {'one kNN, 2048 x 2048, k=16':28s} {base_ms:8.1f} {1.0:10.1f}")
    for extractor, with_mould in (("edgeconv", False), ("pointnet2", False), ("convpoint", False), ("edgeconv", True)):
        cfg = ModelConfig(extractor=extractor, mould=with_mould)
        model = build_model(cfg).eval()
        _, c = run(lambda model=model, w=with_mould: model(frames, mould if w else None))
        t = 1000 * float(np.median(c))
        print(f"   {cfg.name:28s} {t:8.1f} {t / base_ms:10.1f}")


def aruco(tilts=(0, 10, 20, 30, 45, 60), heights=(0.35, 0.2, 0.05), yaws=(0.4, 2.0)) -> None:
    from drapecell.core.learning.demos import default_tools, demo_renderer, load_mould
    from drapecell.core.perception.aruco import DepthView, detect_tools, pose_error

    r = demo_renderer(load_mould("tray"), seed=2)
    tools = default_tools()
    tool = tools["squeegee"]
    by_marker = {t.marker_id: t for t in tools.values()}
    print(
        "\n4. ArUco tool pose against the truth (squeegee, full-resolution colour and depth), per distance and tilt "
        f"(yaws {', '.join(f'{y:.1f}' for y in yaws)} rad): worst flange error, position mm / rotation deg"
    )
    print(f"   {'distance':>8s} {'tilt':>5s} {'found':>5s} {'corners only':>16s} {'with depth':>16s} {'plane points':>12s}")
    worst = {"corners": [0.0, 0.0], "depth": [0.0, 0.0]}
    for h in heights:
        for tilt in tilts:
            rows, found, npts, dist = {"corners": [], "depth": []}, 0, [], []
            for yaw in yaws:
                T = tilted_flange(tilt, yaw, h)
                f = r.render([tool.mesh.transformed(T)])
                dv = DepthView(f.depth, r.depth_intrinsics, r.T_depth_color, r.depth_scale)
                a = detect_tools(f.color, r.color_intrinsics, r.T_world_color, by_marker)
                b = detect_tools(f.color, r.color_intrinsics, r.T_world_color, by_marker, depth=dv)
                dist.append(np.linalg.norm((np.linalg.inv(r.T_world_color) @ T @ tool.T_flange_marker)[:3, 3]))
                if not a or a[0].tool != tool.name:
                    continue
                found += 1
                rows["corners"].append(pose_error(a[0].T_world_flange, T))
                rows["depth"].append(pose_error(b[0].T_world_flange, T))
                npts.append(b[0].depth_points)
            cells = []
            for k in ("corners", "depth"):
                if rows[k]:
                    e = np.asarray(rows[k])
                    mm, deg = 1000 * e[:, 0].max(), np.degrees(e[:, 1].max())
                    worst[k] = [max(worst[k][0], mm), max(worst[k][1], deg)]
                    cells.append(f"{mm:6.1f} / {deg:5.1f}")
                else:
                    cells.append(f"{'-':>14s}")
            print(
                f"   {np.mean(dist):7.2f}m {tilt:4d}° {found:2d}/{len(yaws):<2d} {cells[0]:>16s} {cells[1]:>16s} "
                f"{(min(npts) if npts else 0):12d}"
            )
    print(
        f"   worst over the sweep: corners only {worst['corners'][0]:.1f} mm / {worst['corners'][1]:.1f} deg; "
        f"with depth {worst['depth'][0]:.1f} mm / {worst['depth'][1]:.1f} deg"
    )


def tilted_flange(tilt_deg: float, yaw_rad: float, height_m: float) -> np.ndarray:
    """T_world_flange of a tool pointing down, turned by ``yaw_rad`` and leant by ``tilt_deg``
    (so its marker, facing up, tilts by as much), flange ``height_m`` above the tray's origin."""
    T = np.diag([1.0, -1.0, -1.0, 1.0])
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    a = np.radians(tilt_deg)
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
    T[:3, :3] = Rz @ T[:3, :3] @ Ry
    T[:3, 3] = (0.05, -0.03, height_m)
    return T


def main(argv: list[str]) -> None:
    preprocessing()
    if "--skip-models" not in argv:
        inference()
    if "--skip-aruco" not in argv:
        aruco()


if __name__ == "__main__":
    main(sys.argv[1:])
