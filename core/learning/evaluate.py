"""Evaluation on the held-out mould, per horizon: Chamfer and EMD of each model's rollout against
the recorded frame, beside the identity and constant-velocity baselines and the resampling floor,
and the tool points' end-point error from the simulator's correspondences.

Methods (each predicts where frame t's points are at t + h):
- identity: nothing moves (the paper's Table 2 best).
- constant velocity: each point's displacement from its nearest neighbour in frame t − 1, times h
  (no correspondences exist between independently sampled frames, so the nearest one stands in).
- rigid motion (ICP): the tool's points found off the mould's CAD cloud, its rigid motion over
  the last frames found by ICP and extrapolated at a constant twist (``rigid``), the rest still.
- oracle (floor): the tool's points moved by the true tool motion, the rest still: a perfect
  predictor; its CD/EMD to frame t + h is what independent resampling and occlusion alone cost.
- each model: autoregressive rollout (``models.rollout``).
CD and EMD are in mm² (the losses' m² × 10⁶), end-point error (EPE) in mm, means over windows.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from .dataset import load_recordings, mould_clouds
from .losses import chamfer, emd_exact
from .models import MotionPredictor, rollout
from .rigid import rigid_rollout
from .windows import Window, cut, window_starts

HORIZONS = (1, 5, 10)
RIGID = "rigid motion (ICP)"
MM2 = 1e6


@dataclass
class EvalConfig:
    horizons: tuple[int, ...] = HORIZONS
    stride: int = 4  # frames between window starts
    split: str = "heldout"
    batch: int = 8
    recordings: tuple[str, ...] | None = None  # only these recording ids (None: all of the split)


@dataclass
class EvalResult:
    windows: int
    # metric → method → horizon → value
    cd_mm2: dict[str, dict[int, float]] = field(default_factory=dict)
    emd_mm2: dict[str, dict[int, float]] = field(default_factory=dict)
    epe_mm: dict[str, dict[int, float]] = field(default_factory=dict)
    seconds: float = 0.0


def constant_velocity(frames: torch.Tensor, horizon: int) -> list[torch.Tensor]:
    """B × 4 × N × 6 → per h, frame t's xyz + h · (x_t − nearest point of frame t − 1)."""
    last, prev = frames[:, -1, :, :3], frames[:, -2, :, :3]
    idx = torch.cdist(last, prev).argmin(-1)
    v = last - torch.gather(prev, 1, idx.unsqueeze(-1).expand(-1, -1, 3))
    return [last + h * v for h in range(1, horizon + 1)]


def _predictions(ws: list[Window], models: dict[str, MotionPredictor], moulds: dict[str, np.ndarray], horizon: int):
    frames = torch.from_numpy(np.stack([w.frames for w in ws]))
    last = frames[:, -1, :, :3]
    oracle = torch.from_numpy(np.stack([w.tool_future for w in ws]))
    cads = np.stack([moulds[w.mould] for w in ws])
    rigid = torch.from_numpy(rigid_rollout(frames.numpy(), cads, horizon).astype(np.float32))
    preds = {
        "identity": [last] * horizon,
        "constant velocity": constant_velocity(frames, horizon),
        RIGID: list(rigid.unbind(1)),
        "oracle (floor)": list(oracle.unbind(1)),
    }
    with torch.no_grad():
        for name, model in models.items():
            cad = torch.from_numpy(np.stack([moulds[w.mould] for w in ws])) if model.cfg.mould else None
            preds[name] = [p[..., :3] for p in rollout(model, frames, horizon, cad)]
    return preds, oracle


def evaluate(
    dataset: str | Path,
    models: dict[str, MotionPredictor],
    cfg: EvalConfig | None = None,
    progress: Callable[[int, int], None] = lambda done, total: None,
) -> EvalResult:
    cfg = cfg or EvalConfig()
    started = time.perf_counter()
    recs = load_recordings(dataset, (cfg.split,))
    if cfg.recordings is not None:
        recs = [r for r in recs if r.id in cfg.recordings]
    if not recs:
        raise ValueError(f"{dataset} has no '{cfg.split}' recordings" + (f" among {cfg.recordings}" if cfg.recordings else ""))
    moulds = mould_clouds(dataset)
    H = max(cfg.horizons)
    windows = [cut(r, t, H) for r in recs for t in window_starts(len(r.points), H, cfg.stride)]
    sums: dict[str, dict[str, dict[int, float]]] = {"cd": {}, "emd": {}, "epe": {}}
    for i in range(0, len(windows), cfg.batch):
        ws = windows[i : i + cfg.batch]
        preds, oracle = _predictions(ws, models, moulds, H)
        tool = torch.from_numpy(np.stack([w.tool for w in ws]))
        for h in cfg.horizons:
            target = torch.from_numpy(np.stack([w.future[h - 1, :, :3] for w in ws]))
            for name, p in preds.items():
                p_h = p[h - 1]
                err = (p_h - oracle[:, h - 1]).norm(dim=-1)
                # per window: mean over its tool points (windows without tool points count 0 tool points)
                n_tool = tool.sum(-1).clamp(min=1)
                epe = ((err * tool).sum(-1) / n_tool)[tool.any(-1)]
                for key, val in (("cd", chamfer(p_h, target).sum()), ("emd", emd_exact(p_h, target).sum()), ("epe", epe.sum())):
                    sums[key].setdefault(name, {}).setdefault(h, 0.0)
                    sums[key][name][h] += float(val)
        progress(min(i + cfg.batch, len(windows)), len(windows))
    n = len(windows)
    n_tool = sum(int(w.tool.any()) for w in windows)
    res = EvalResult(n, seconds=0.0)
    res.cd_mm2 = {m: {h: v / n * MM2 for h, v in d.items()} for m, d in sums["cd"].items()}
    res.emd_mm2 = {m: {h: v / n * MM2 for h, v in d.items()} for m, d in sums["emd"].items()}
    res.epe_mm = {m: {h: v / max(n_tool, 1) * 1e3 for h, v in d.items()} for m, d in sums["epe"].items()}
    res.seconds = time.perf_counter() - started
    return res


def reproducible_subset(dataset: str | Path, model: MotionPredictor, cfg: EvalConfig, count: int = 1) -> dict:
    """The evaluation of the first ``count`` held-out recordings alone, with each one's points'
    sha256: recording r of a mould does not depend on the others (``dataset.seeded``), so a test can
    rebuild just these, check they are the same bytes, and re-evaluate the model to these figures."""
    import hashlib

    import h5py

    with h5py.File(dataset, "r") as f:
        ids = sorted(k for k, g in f["recordings"].items() if g.attrs["split"] == cfg.split)[:count]
        sha = {k: hashlib.sha256(f["recordings"][k]["points"][()].tobytes()).hexdigest() for k in ids}
    res = evaluate(dataset, {"shipped": model}, replace(cfg, recordings=tuple(ids)))
    return {
        "recordings": ids,
        "points_sha256": sha,
        "eval_config": asdict(cfg) | {"recordings": ids},
        **{k: v for k, v in asdict(res).items() if k != "seconds"},
    }


def markdown(res: EvalResult, title: str = "Held-out mould") -> str:
    hs = sorted(next(iter(res.cd_mm2.values())))
    head = (
        "| method | "
        + " | ".join(f"CD h={h} [mm²]" for h in hs)
        + " | "
        + " | ".join(f"EMD h={h} [mm²]" for h in hs)
        + " | "
        + " | ".join(f"tool EPE h={h} [mm]" for h in hs)
        + " |"
    )
    rows = [f"### {title} ({res.windows} windows)", "", head, "|" + "---|" * (1 + 3 * len(hs))]
    for m in res.cd_mm2:
        cells = [f"{res.cd_mm2[m][h]:.2f}" for h in hs] + [f"{res.emd_mm2[m][h]:.2f}" for h in hs] + [f"{res.epe_mm[m][h]:.2f}" for h in hs]
        rows.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def plot(res: EvalResult, path: str | Path, ratio_limits: tuple[float, float] = (0.8, 1.15)) -> None:
    """CD and EMD as ratios to the identity (the differences are a few per cent, a constant-velocity
    curve would flatten them; methods beyond ``ratio_limits`` are named in the panel), EPE in mm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4.2))
    colour = {m: f"C{i}" for i, m in enumerate(res.cd_mm2)}  # one colour per method in every panel
    for ax, (metric, data) in zip(axes[:2], (("Chamfer", res.cd_mm2), ("EMD", res.emd_mm2))):
        ident, off = data["identity"], []
        for m, d in data.items():
            hs = sorted(d)
            r = [d[h] / ident[h] for h in hs]
            if max(r) > ratio_limits[1] or min(r) < ratio_limits[0]:
                off.append(f"{m}: up to ×{max(r):.1f}")
                continue
            ax.plot(hs, r, marker="o", label=m, color=colour[m], linestyle="--" if m == "oracle (floor)" else "-")
        ax.set_ylim(*ratio_limits)
        ax.set_xlabel("horizon [frames, 30 fps]")
        ax.set_ylabel(f"{metric} / identity's")
        ax.set_title(metric + (f"\n(off scale: {'; '.join(off)})" if off else ""), fontsize=9)
    for m, d in res.epe_mm.items():
        hs = sorted(d)
        axes[2].plot(hs, [d[h] for h in hs], marker="o", label=m, color=colour[m], linestyle="--" if m == "oracle (floor)" else "-")
    axes[2].set_xlabel("horizon [frames, 30 fps]")
    axes[2].set_ylabel("tool end-point error [mm]")
    axes[2].set_title("tool end-point error", fontsize=9)
    axes[2].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
