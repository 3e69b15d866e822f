"""``drapecell dataset build``, ``drapecell train`` and ``drapecell evaluate``, with progress bars.

Heavy imports (torch, h5py, the renderer) happen inside the commands, so the rest of the CLI
starts as fast as before.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import typer

dataset_app = typer.Typer(no_args_is_help=True, help="The learning dataset (RWTH section 3.3).")


def _bar(description: str):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    return Progress(TextColumn(description), BarColumn(), MofNCompleteColumn(), TextColumn("{task.description}"),
                    TimeElapsedColumn(), TimeRemainingColumn())


@dataset_app.command("build")
def build(out: Annotated[Path, typer.Argument(help="HDF5 file to write")] = Path("runs/learning/dataset.h5"),
          recordings_per_mould: int = 6, heldout_recordings: int = 4, frames: int = 40, points: int = 512,
          resolution_scale: float = 0.5, seed: int = 0) -> None:
    """Render expert demonstrations on the example moulds and write the point-cloud dataset
    (defaults: 22 recordings × 40 frames × 512 points, about 1 min on 2 cores)."""
    from .dataset import BuildConfig, build_dataset

    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = BuildConfig(recordings_per_mould=recordings_per_mould, heldout_recordings=heldout_recordings,
                      frames=frames, points=points, resolution_scale=resolution_scale, seed=seed)
    with _bar("building") as bar:
        task = bar.add_task("", total=1)
        report = build_dataset(out, cfg, lambda d, t, w: bar.update(task, completed=d, total=t, description=w))
    typer.echo(json.dumps(asdict(report), indent=2))


def train_command(dataset: Annotated[Path, typer.Argument(help="HDF5 dataset")] = Path("runs/learning/dataset.h5"),
                  out: Annotated[Path, typer.Option(help="checkpoint to write")] = Path("runs/learning/edgeconv.pt"),
                  extractor: Annotated[str, typer.Option(help="edgeconv | pointnet2 | convpoint")] = "edgeconv",
                  mould: Annotated[bool, typer.Option(help="the 'M' variant: the mould's CAD cloud as input")] = False,
                  steps: int = 150, batch: int = 4, lr: float = 1e-3, seed: int = 0, threads: int = 1,
                  correspondence: Annotated[float, typer.Option(
                      help="weight of a per-point loss on the simulator's true tool motion (0: the paper's loss)")] = 0.0,
                  ) -> None:
    """Train a motion predictor (one-step-ahead, α·CD + β·EMD); default about 2 min on 2 cores."""
    import torch

    from .models import ModelConfig
    from .models.extractors import EXTRACTORS
    from .train import TrainConfig, train

    if extractor not in EXTRACTORS:
        raise typer.BadParameter(f"extractor must be one of {sorted(EXTRACTORS)}, got {extractor!r}")
    torch.set_num_threads(threads)
    cfg = TrainConfig(ModelConfig(extractor, mould), steps=steps, batch=batch, lr=lr, seed=seed,
                      correspondence=correspondence)
    with _bar("training") as bar:
        task = bar.add_task("", total=steps)
        report = train(dataset, out, cfg, lambda s, t, loss: bar.update(task, completed=s, description=f"loss {loss:.3g} m²"))
    typer.echo(f"{report.model}: {report.parameters} parameters, {report.steps} steps in {report.seconds:.0f} s → {out}")
    typer.echo("val one-step CD [mm²] by step (step 0 = identity): "
               + ", ".join(f"{s}: {v * 1e6:.2f}" for s, v in report.val_chamfer))


def evaluate_command(checkpoints: Annotated[list[Path], typer.Argument(help="trained checkpoints")],
                     dataset: Annotated[Path, typer.Option(help="HDF5 dataset")] = Path("runs/learning/dataset.h5"),
                     out: Annotated[Path, typer.Option(help="folder for results.md and results.png")] = Path("runs/learning/eval"),
                     stride: int = 4, threads: int = 1) -> None:
    """CD, EMD and tool end-point error per horizon (1, 5, 10) on the held-out mould, beside the
    identity, constant-velocity and resampling-floor baselines; writes a markdown table and a PNG."""
    import torch

    from .evaluate import EvalConfig, evaluate, markdown, plot
    from .train import load_model

    torch.set_num_threads(threads)
    models = {}
    for c in checkpoints:
        model = load_model(c)
        models[f"{model.cfg.name} ({c.stem})"] = model
    with _bar("evaluating") as bar:
        task = bar.add_task("", total=1)
        res = evaluate(dataset, models, EvalConfig(stride=stride), lambda d, t: bar.update(task, completed=d, total=t))
    out.mkdir(parents=True, exist_ok=True)
    table = markdown(res)
    (out / "results.md").write_text(table)
    (out / "results.json").write_text(json.dumps(asdict(res), indent=2) + "\n")
    plot(res, out / "results.png")
    typer.echo(table + f"\n{res.seconds:.0f} s; written to {out}/results.md and results.png")
