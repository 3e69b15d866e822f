"""Training a motion predictor on the dataset's ``train`` split, one-step-ahead (h = 1).

Each step draws ``batch`` windows from random training recordings, each recording augmented with
its own rotation/flip/scale (section 3.4), and minimises α·CD + β·EMD between the last frame moved
by the predicted motion and the next frame. AdamW lr 1e-3, weight decay 1e-4 (Deng & Zakhor).
The ``val`` split's one-step Chamfer is measured before training (the identity, as the head
starts at zero) and every ``val_every`` steps, so a run shows whether it ever beat the identity.
The default config trains in about 2–3 minutes on 2 CPU cores at M = 512.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .augment import AugmentParams
from .dataset import Recording, load_recordings, mould_clouds
from .losses import chamfer, motion_loss
from .models import ModelConfig, MotionPredictor, build_model
from .windows import cut, window_starts


@dataclass
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    steps: int = 150
    batch: int = 4
    lr: float = 1e-3
    weight_decay: float = 1e-4
    alpha: float = 1.0  # Chamfer weight
    beta: float = 0.02  # EMD weight
    # Weight of a per-point squared error against the simulator's correspondences (tool points
    # moved rigidly, the rest still). 0 = the paper's unsupervised loss; the paper had no such truth.
    correspondence: float = 0.0
    augment: bool = True
    val_every: int = 50
    val_windows: int = 24
    val_seed: int = 0  # which val windows: fixed apart from the training seed, so runs compare
    seed: int = 0


@dataclass
class TrainReport:
    path: str
    model: str
    parameters: int
    steps: int
    seconds: float
    train_loss: list[float]  # per step [m²]
    val_chamfer: list[tuple[int, float]]  # (step, mean one-step CD [m²]); step 0 = the identity


def _stack(windows: list, moulds: dict[str, np.ndarray], params: list[AugmentParams | None], use_mould: bool):
    frames = torch.from_numpy(np.stack([w.frames for w in windows]))
    target = torch.from_numpy(np.stack([w.future[0, :, :3] for w in windows]))
    true_next = torch.from_numpy(np.stack([w.tool_future[0] for w in windows]))
    cad = None
    if use_mould:
        cad = torch.from_numpy(np.stack([(p.apply(moulds[w.mould]) if p else moulds[w.mould]) for w, p in zip(windows, params)]))
    return frames, target, true_next, cad


def validation_chamfer(model: MotionPredictor, recs: list[Recording], moulds: dict[str, np.ndarray], n: int, seed: int) -> float:
    """Mean one-step CD [m²] over ``n`` fixed windows of ``recs`` (seeded: the same windows each time)."""
    rng = np.random.default_rng(seed)
    starts = [(r, t) for r in recs for t in window_starts(len(r.points), 1, 1)]
    chosen = [starts[i] for i in rng.choice(len(starts), size=min(n, len(starts)), replace=False)]
    total = 0.0
    with torch.no_grad():
        for i in range(0, len(chosen), 8):
            ws = [cut(r, t, 1) for r, t in chosen[i:i + 8]]
            frames, target, _, cad = _stack(ws, moulds, [None] * len(ws), model.cfg.mould)
            total += float(chamfer(frames[:, -1, :, :3] + model(frames, cad), target).sum())
    return total / len(chosen)


def train(dataset: str | Path, out: str | Path, cfg: TrainConfig | None = None,
          progress: Callable[[int, int, float], None] = lambda step, total, loss: None) -> TrainReport:
    """Train and save ``out`` (a torch checkpoint: weights, model and train config, history)."""
    cfg = cfg or TrainConfig()
    started = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    train_recs = load_recordings(dataset, ("train",))
    val_recs = load_recordings(dataset, ("val",)) or train_recs
    if not train_recs:
        raise ValueError(f"{dataset} has no 'train' recordings; build it with `drapecell dataset build`")
    moulds = mould_clouds(dataset)
    model = build_model(cfg.model, cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    losses, val = [], [(0, validation_chamfer(model, val_recs, moulds, cfg.val_windows, cfg.val_seed))]
    for step in range(1, cfg.steps + 1):
        windows, params = [], []
        for _ in range(cfg.batch):
            rec = train_recs[int(rng.integers(len(train_recs)))]
            p = AugmentParams.draw(rng) if cfg.augment else None
            t = int(rng.integers(3, len(rec.points) - 1))
            windows.append(cut(rec, t, 1, p))
            params.append(p)
        frames, target, true_next, cad = _stack(windows, moulds, params, cfg.model.mould)
        model.train()
        pred = frames[:, -1, :, :3] + model(frames, cad)
        loss = motion_loss(pred, target, cfg.alpha, cfg.beta, generator=gen)
        if cfg.correspondence:
            loss = loss + cfg.correspondence * (pred - true_next).pow(2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        progress(step, cfg.steps, losses[-1])
        if step % cfg.val_every == 0 or step == cfg.steps:
            model.eval()
            val.append((step, validation_chamfer(model, val_recs, moulds, cfg.val_windows, cfg.val_seed)))
    report = TrainReport(str(out), cfg.model.name, sum(p.numel() for p in model.parameters()), cfg.steps,
                         time.perf_counter() - started, losses, val)
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"model": asdict(cfg.model), "state_dict": model.state_dict(), "train": json.dumps(asdict(cfg)),
                "dataset": str(dataset), "val_chamfer": val, "seconds": report.seconds}, out)
    return report


def load_model(path: str | Path) -> MotionPredictor:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    model = MotionPredictor(ModelConfig(**ckpt["model"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()
