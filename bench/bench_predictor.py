"""Motion-predictor inference on one core at M = 2048: the rigid-flow model against the flow model
and a k-nearest-neighbour query, all timed in the same run.

Run: ``.venv/bin/python bench/bench_predictor.py`` (about a minute; ``--points 512`` for the
dataset's default size). Everything runs on one thread (numpy/BLAS, scipy's k-d tree, torch).

The input is one real window, not random points: one held-out (dome) recording rendered at
848 × 480 and preprocessed to M points as ``drapecell dataset build`` does (into a temporary file,
about 20 s), so the tool is segmented, ICP aligns real tool clouds and the k-d tree sees a real
surface. Untrained weights (the cost does not depend on them). Per method: median and p90 of this
thread's CPU time over ``--repeats`` calls (the machine may be shared: CPU time is what one core
spends), and the ratio to one ``cdist`` + ``topk`` kNN of M × M points (k = 16), the cost every
layer of the flow model pays at least once. Goal: under 50 ms per predicted step.

- one kNN, cdist + topk: the baseline;
- one kNN, k-d tree: the rigid-flow model's neighbour search (scipy's ``cKDTree``);
- edgeconv-M (flow): the shipped architecture, one forward = one predicted frame;
- rigid motion (ICP): the non-learned baseline, segmentation + ICP + 10 frames extrapolated;
- rigid-flow-M, 1 frame: one forward predicting one frame (segmentation, three ICPs, the graph,
  the network);
- rigid-flow-M, 10 frames: one forward predicting ten frames, and that divided by ten (it predicts
  the horizon at once, so a frame costs a tenth);
- of which priors: the non-learned part of a forward (segmentation, ICP, the graph).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402  (after the thread settings above)

GOAL_MS = 50.0


def timed(fn, repeats: int) -> np.ndarray:
    """This thread's CPU seconds for each of ``repeats`` calls (after one warm-up call)."""
    fn()
    out = []
    for _ in range(repeats):
        c = time.thread_time()
        fn()
        out.append(time.thread_time() - c)
    return np.asarray(out)


def window(points: int, folder: Path):
    """frames 1 × 4 × M × 6 and the dome's CAD cloud 1 × M × 6 from one rendered recording."""
    import torch

    from drapecell.core.learning.dataset import BuildConfig, build_dataset, load_recordings, mould_clouds
    from drapecell.core.learning.windows import cut

    path = folder / "bench.h5"
    started = time.perf_counter()
    build_dataset(path, BuildConfig(train_moulds=(), heldout_recordings=1, frames=12, points=points, resolution_scale=1.0, seed=0))
    rec = load_recordings(path)[0]
    t = 8
    w = cut(rec, t, 1)
    print(
        f"input: {rec.id}, frames {t - 3}…{t}, M = {points}, {int(w.tool.sum())} tool points (sim label); built in {time.perf_counter() - started:.0f} s"
    )
    return torch.from_numpy(w.frames[None]), torch.from_numpy(mould_clouds(path)[rec.mould][None])


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=2048)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)

    import torch

    from drapecell.core.learning.models import ModelConfig, build_model, rollout
    from drapecell.core.learning.models.common import knn
    from drapecell.core.learning.models.rigid_flow import tree_knn
    from drapecell.core.learning.rigid import rigid_rollout

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        frames, cad = window(args.points, Path(tmp))
    flow = build_model(ModelConfig("edgeconv", True)).eval()
    rigid_flow = build_model(ModelConfig("edgeconv", True, arch="rigid-flow")).eval()
    xyz = frames[:, -1, :, :3]
    xyz_np = xyz[0].double().numpy()
    frames_np, cad_np = frames.numpy(), cad.numpy()
    rows: list[tuple[str, np.ndarray, int]] = []  # name, CPU s per call, frames predicted per call
    with torch.inference_mode():
        rows.append(("one kNN, cdist + topk (k = 16)", timed(lambda: knn(xyz, xyz, 16), args.repeats), 0))
        rows.append(("one kNN, k-d tree (k = 16)", timed(lambda: tree_knn(xyz_np, 16), args.repeats), 0))
        rows.append(("edgeconv-M (flow), 1 frame", timed(lambda: flow(frames, cad), args.repeats), 1))
        rows.append(("rigid motion (ICP), 10 frames", timed(lambda: rigid_rollout(frames_np, cad_np, 10), args.repeats), 10))
        rows.append(("rigid-flow-M, 1 frame", timed(lambda: rollout(rigid_flow, frames, 1, cad), args.repeats), 1))
        rows.append(("rigid-flow-M, 10 frames", timed(lambda: rollout(rigid_flow, frames, 10, cad), args.repeats), 10))
        rows.append(("  of which priors (no network)", timed(lambda: rigid_flow.priors(frames, cad), args.repeats), 0))
    base = float(np.median(rows[0][1]))
    flow_ms = 1000 * float(np.median(rows[2][1]))
    print(
        f"\nM = {args.points}, batch 1, torch {torch.__version__}, {torch.get_num_threads()} thread; CPU ms, median / p90 of {args.repeats}"
    )
    print(f"{'method':34s} {'per call':>17s} {'per frame':>10s} {'x kNN':>7s} {'x flow':>7s}")
    for name, c, n in rows:
        med = 1000 * float(np.median(c))
        per_frame = f"{med / n:10.1f}" if n else f"{'':10s}"
        print(f"{name:34s} {med:8.1f} / {1000 * np.percentile(c, 90):6.1f} {per_frame} {med / 1000 / base:7.2f} {med / flow_ms:7.3f}")
    one = 1000 * float(np.median(rows[4][1]))
    print(
        f"\nrigid-flow-M, one predicted frame: {one:.1f} ms ({'under' if one < GOAL_MS else 'OVER'} the {GOAL_MS:.0f} ms goal); "
        f"edgeconv-M: {flow_ms:.1f} ms; ratio {flow_ms / one:.1f}x"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
