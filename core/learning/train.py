"""Training a motion predictor on the dataset's ``train`` split.

Each step draws ``batch`` windows from random training recordings, each recording augmented with
its own rotation/flip/scale (section 3.4), rolls the model out ``unroll`` frames (its own
predictions fed back as the newest frame, exactly as ``evaluate`` does up to h = 10) and minimises,
averaged over the unrolled steps,

    α·CD + β·EMD  (the paper's loss, against the recorded frame t + k)
    + γ·correspondence  (squared error against where frame t's points truly are at t + k).

The defaults (γ = 100, ``unroll`` = 2, 500 steps of batch 4, cosine from 1e-3 after 20 warm-up
steps) are the shipped model's; ``correspondence=0, unroll=1`` is the paper's one-step unsupervised
training (``--correspondence 0 --unroll 1``). The correspondence term
uses the simulator's truth (the tool's points move rigidly with its known flange pose, the rest
stay): legitimate supervision the recordings carry, which the RWTH data did not have. It matters
because independent FPS per frame makes the CD/EMD target noisier than one frame's motion,
so those gradients alone mostly teach the model to chase resampling noise. Unrolling
matters because from the second rolled-out step on the model sees frames whose points are its own
moved points, not freshly resampled ones; trained only one step ahead, it drifts by h = 10.

Where the compute is: ``device`` "cpu" or "cuda" (on CUDA the forward pass and the loss run under
bfloat16 autocast — automatic mixed precision whose exponent range needs no loss scaler); and
data-parallel training over several processes with ``torch.distributed`` when started by
``torchrun`` (gloo on CPU, NCCL on CUDA). Every process draws the same global batch from the
same seeded generator and trains on its own share of it (``batch`` must divide by the number of
processes); the gradients are averaged over the processes before each step, so N processes make
the same model as one, up to the order of floating-point sums. Process 0 validates and writes the
checkpoint.

AdamW 1e-3, weight decay 1e-4 (Deng & Zakhor), with a linear warm-up and cosine decay by default;
the loss is back-propagated in (1 cm)², not m², so Adam's ε does not damp the steps.
The ``val`` split's one-step Chamfer and tool end-point error are measured before training (the
identity, as the head starts at zero) and every ``val_every`` steps.
"""

from __future__ import annotations

import json
import os
import time
from contextlib import nullcontext
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from .augment import AugmentParams
from .dataset import Recording, load_recordings, mould_clouds
from .losses import chamfer, correspondence_loss, motion_loss
from .models import ModelConfig, MotionPredictor, build_model, rollout
from .windows import cut, window_starts


@dataclass
class TrainConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    steps: int = 500
    batch: int = 4
    lr: float = 1e-3
    lr_schedule: str = "cosine"  # constant | cosine (linear warm-up over warmup_steps, then cosine to 0)
    warmup_steps: int = 20
    weight_decay: float = 1e-4
    alpha: float = 1.0  # Chamfer weight
    beta: float = 0.02  # EMD weight
    # Weight γ of a per-point squared error against the simulator's correspondences (tool points
    # moved rigidly, the rest still). 0 = the paper's unsupervised loss; the paper had no such truth.
    correspondence: float = 100.0
    unroll: int = 2  # frames rolled out per training window (1 = one-step-ahead, the paper's)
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
    val_epe: list[tuple[int, float]] = field(default_factory=list)  # (step, one-step tool end-point error [m])


def _stack(windows: list, moulds: dict[str, np.ndarray], params: list[AugmentParams | None], use_mould: bool):
    """Batch tensors: frames B × 4 × N × 6, recorded futures B × U × N × 3, true futures of frame t's
    points B × U × N × 3, tool mask B × N, the mould clouds (augmented like their windows) or None."""
    frames = torch.from_numpy(np.stack([w.frames for w in windows]))
    target = torch.from_numpy(np.stack([w.future[..., :3] for w in windows]))
    true_future = torch.from_numpy(np.stack([w.tool_future for w in windows]))
    tool = torch.from_numpy(np.stack([w.tool for w in windows]))
    cad = None
    if use_mould:
        cad = torch.from_numpy(np.stack([(p.apply(moulds[w.mould]) if p else moulds[w.mould]) for w, p in zip(windows, params)]))
    return frames, target, true_future, tool, cad


def validation(model: MotionPredictor, recs: list[Recording], moulds: dict[str, np.ndarray], n: int, seed: int) -> tuple[float, float]:
    """(mean one-step CD [m²], mean one-step tool end-point error [m]) over ``n`` fixed windows of
    ``recs`` (seeded: the same windows each time, whatever the training seed)."""
    rng = np.random.default_rng(seed)
    starts = [(r, t) for r in recs for t in window_starts(len(r.points), 1, 1)]
    chosen = [starts[i] for i in rng.choice(len(starts), size=min(n, len(starts)), replace=False)]
    cd, epe, n_tool = 0.0, 0.0, 0
    dev = next(model.parameters()).device
    with torch.no_grad():
        for i in range(0, len(chosen), 8):
            ws = [cut(r, t, 1) for r, t in chosen[i : i + 8]]
            batch = _stack(ws, moulds, [None] * len(ws), model.cfg.mould)
            frames, target, true_future, tool, cad = (x.to(dev) if x is not None else None for x in batch)
            pred = frames[:, -1, :, :3] + model(frames, cad)
            cd += float(chamfer(pred, target[:, 0]).sum())
            err = (pred - true_future[:, 0]).norm(dim=-1)
            has = tool.any(-1)
            epe += float(((err * tool).sum(-1) / tool.sum(-1).clamp(min=1))[has].sum())
            n_tool += int(has.sum())
    return cd / len(chosen), epe / max(n_tool, 1)


def validation_chamfer(model: MotionPredictor, recs: list[Recording], moulds: dict[str, np.ndarray], n: int, seed: int) -> float:
    """Mean one-step CD [m²] over ``n`` fixed windows of ``recs`` (see ``validation``)."""
    return validation(model, recs, moulds, n, seed)[0]


def learning_rate(cfg: TrainConfig, step: int) -> float:
    """The rate for ``step`` (1-based): constant, or linear warm-up then cosine decay to zero, so
    the last steps settle instead of hopping between noisy batches."""
    if cfg.lr_schedule == "constant":
        return cfg.lr
    if cfg.lr_schedule != "cosine":
        raise ValueError(f"lr_schedule must be 'constant' or 'cosine', got {cfg.lr_schedule!r}")
    if step <= cfg.warmup_steps:
        return cfg.lr * step / max(cfg.warmup_steps, 1)
    progress = (step - cfg.warmup_steps) / max(cfg.steps - cfg.warmup_steps, 1)
    return float(cfg.lr * 0.5 * (1.0 + np.cos(np.pi * min(progress, 1.0))))


def training_loss(
    model: MotionPredictor,
    frames: torch.Tensor,
    target: torch.Tensor,
    true_future: torch.Tensor,
    cad: torch.Tensor | None,
    cfg: TrainConfig,
    gen: torch.Generator,
) -> torch.Tensor:
    """α·CD + β·EMD + γ·correspondence averaged over ``target.shape[1]`` rolled-out steps [m²]
    (gradients flow through the whole rollout, as the predictions feed the later steps)."""
    preds = rollout(model, frames, target.shape[1], cad)
    total = frames.new_zeros(())
    for k, p in enumerate(preds):
        xyz = p[..., :3]
        if cfg.alpha or cfg.beta:
            total = total + motion_loss(xyz, target[:, k], cfg.alpha, cfg.beta, generator=gen)
        if cfg.correspondence:
            total = total + cfg.correspondence * correspondence_loss(xyz, true_future[:, k])
    return total / len(preds)


DEVICES = ("cpu", "cuda")


@dataclass
class Parallel:
    """This process's place in a ``torchrun`` job (rank 0 of 1 when started alone)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @classmethod
    def from_env(cls) -> "Parallel":
        """torchrun sets RANK, WORLD_SIZE and LOCAL_RANK for each process it starts."""
        return cls(int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1)), int(os.environ.get("LOCAL_RANK", 0)))


def resolve_device(device: str, par: Parallel) -> torch.device:
    """``device`` ("cpu" | "cuda") as a torch device; under torchrun on CUDA, this process's GPU."""
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "cuda":
        if not torch.cuda.is_available():
            raise ValueError("--device cuda: torch finds no CUDA device on this machine (use --device cpu)")
        return torch.device("cuda", par.local_rank % torch.cuda.device_count())
    return torch.device("cpu")


def _average_gradients(model: torch.nn.Module, world: int) -> None:
    """All-reduce every gradient to its mean over the ``world`` processes (missing ones count 0)."""
    import torch.distributed as dist

    for p in model.parameters():
        if p.grad is None:
            p.grad = torch.zeros_like(p)
        dist.all_reduce(p.grad, op=dist.ReduceOp.SUM)
        p.grad /= world


def train(
    dataset: str | Path,
    out: str | Path,
    cfg: TrainConfig | None = None,
    progress: Callable[[int, int, float], None] = lambda step, total, loss: None,
    device: str = "cpu",
) -> TrainReport:
    """Train and save ``out`` (a torch checkpoint: weights, model and train config, history).

    Under ``torchrun`` (WORLD_SIZE > 1) this joins the process group and trains data-parallel;
    only process 0 validates and writes ``out`` (the others' reports carry the training losses)."""
    cfg = cfg or TrainConfig()
    par = Parallel.from_env()
    dev = resolve_device(device, par)
    if par.world > 1:
        import torch.distributed as dist

        if cfg.batch % par.world:
            raise ValueError(f"batch {cfg.batch} does not divide among {par.world} processes")
        if not dist.is_initialized():
            dist.init_process_group("nccl" if dev.type == "cuda" else "gloo")
    try:
        return _train(dataset, out, cfg, progress, dev, par)
    finally:
        if par.world > 1:
            import torch.distributed as dist

            dist.barrier()
            dist.destroy_process_group()


def _train(dataset, out, cfg: TrainConfig, progress, dev: torch.device, par: Parallel) -> TrainReport:
    started = time.perf_counter()
    rng = np.random.default_rng(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    train_recs = load_recordings(dataset, ("train",))
    val_recs = load_recordings(dataset, ("val",)) or train_recs
    if not train_recs:
        raise ValueError(f"{dataset} has no 'train' recordings; build it with `drapecell dataset build`")
    moulds = mould_clouds(dataset)
    model = build_model(cfg.model, cfg.seed).to(dev)
    autocast = torch.autocast("cuda", dtype=torch.bfloat16) if dev.type == "cuda" else nullcontext()
    if cfg.unroll < 1:
        raise ValueError(f"unroll must be at least 1, got {cfg.unroll}")
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    # Gradients of a loss in m² (about 1e-6 here) are so small that Adam's ε (1e-8) swamps its
    # normalisation and the steps shrink far below lr (measured: a fixed batch barely fits in 60 steps
    # at 1e-3). So the loss is back-propagated in the head's own unit (1 cm)²; it is reported in m².
    loss_scale = 1.0 / cfg.model.motion_scale_m**2
    nan = float("nan")
    cd0, epe0 = validation(model, val_recs, moulds, cfg.val_windows, cfg.val_seed) if par.rank == 0 else (nan, nan)
    losses, val, val_epe = [], [(0, cd0)], [(0, epe0)]
    for step in range(1, cfg.steps + 1):
        windows, params = [], []
        for _ in range(cfg.batch):
            rec = train_recs[int(rng.integers(len(train_recs)))]
            p = AugmentParams.draw(rng) if cfg.augment else None
            t = int(rng.integers(3, len(rec.points) - cfg.unroll))
            windows.append(cut(rec, t, cfg.unroll, p))
            params.append(p)
        # every process drew the same global batch; each trains on its own share of it
        share = slice(par.rank * cfg.batch // par.world, (par.rank + 1) * cfg.batch // par.world)
        frames, target, true_future, _, cad = _stack(windows[share], moulds, params[share], cfg.model.mould)
        frames, target, true_future = frames.to(dev), target.to(dev), true_future.to(dev)
        cad = cad.to(dev) if cad is not None else None
        for group in opt.param_groups:
            group["lr"] = learning_rate(cfg, step)
        model.train()
        with autocast:
            loss = training_loss(model, frames, target, true_future, cad, cfg, gen)
        opt.zero_grad()
        (loss.float() * loss_scale).backward()
        if par.world > 1:
            _average_gradients(model, par.world)
            loss = loss.detach().float().clone()
            torch.distributed.all_reduce(loss)
            loss /= par.world
        opt.step()
        losses.append(loss.item())
        progress(step, cfg.steps, losses[-1])
        if par.rank == 0 and (step % cfg.val_every == 0 or step == cfg.steps):
            model.eval()
            cd, epe = validation(model, val_recs, moulds, cfg.val_windows, cfg.val_seed)
            val.append((step, cd))
            val_epe.append((step, epe))
    report = TrainReport(
        str(out), cfg.model.name, sum(p.numel() for p in model.parameters()), cfg.steps, time.perf_counter() - started, losses, val, val_epe
    )
    if par.rank != 0:
        return report
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "model": asdict(cfg.model),
            "state_dict": {k: v.cpu() for k, v in model.state_dict().items()},
            "train": json.dumps(asdict(cfg)),
            "dataset": str(dataset),
            "val_chamfer": val,
            "val_epe": val_epe,
            "seconds": report.seconds,
            "threads": torch.get_num_threads(),
            "device": dev.type,
            "processes": par.world,
        },
        out,
    )
    return report


def train_command(cfg: TrainConfig, dataset: str | Path, out: str | Path, threads: int = 1) -> str:
    """The ``drapecell train`` command line that trains with ``cfg`` (every option spelled out, so it
    stays right when defaults change; a card records it)."""
    defaults = TrainConfig()
    fixed = ("weight_decay", "augment", "val_every", "val_windows", "val_seed")
    for key in fixed:
        if getattr(cfg, key) != getattr(defaults, key):
            raise ValueError(f"`drapecell train` has no option for {key} (config has {getattr(cfg, key)!r})")
    if asdict(cfg.model) != asdict(ModelConfig(cfg.model.extractor, cfg.model.mould, arch=cfg.model.arch)):
        raise ValueError(f"`drapecell train` sets only arch, extractor and mould of the model, config has {cfg.model}")
    arch = f"--arch {cfg.model.arch} " if cfg.model.arch != "flow" else ""
    return (
        f"drapecell train {dataset} --out {out} {arch}--extractor {cfg.model.extractor} "
        f"{'--mould' if cfg.model.mould else '--no-mould'} --steps {cfg.steps} --batch {cfg.batch} --lr {cfg.lr:g} "
        f"--lr-schedule {cfg.lr_schedule} --warmup-steps {cfg.warmup_steps} --alpha {cfg.alpha:g} --beta {cfg.beta:g} "
        f"--correspondence {cfg.correspondence:g} --unroll {cfg.unroll} --seed {cfg.seed} --threads {threads}"
    )


def load_config(path: str | Path) -> TrainConfig:
    """The train config a checkpoint was made with."""
    raw = json.loads(torch.load(path, map_location="cpu", weights_only=True)["train"])
    return TrainConfig(**{**raw, "model": ModelConfig(**raw["model"])})


def load_model(path: str | Path) -> MotionPredictor:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    model = build_model(ModelConfig(**ckpt["model"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()
