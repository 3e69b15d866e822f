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

    return Progress(
        TextColumn(description),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.description}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )


@dataset_app.command("build")
def build(
    out: Annotated[Path, typer.Argument(help="HDF5 file to write")] = Path("runs/learning/dataset.h5"),
    recordings_per_mould: int = 6,
    heldout_recordings: int = 4,
    frames: int = 40,
    points: int = 512,
    resolution_scale: float = 0.5,
    seed: int = 0,
    people: Annotated[
        int, typer.Option(help="laminators with their own habits (recording r by person r mod N); 0: every style drawn on its own")
    ] = 6,
) -> None:
    """Render expert demonstrations on the example moulds and write the point-cloud dataset
    (defaults: 22 recordings × 40 frames × 512 points by 6 people, about 1 min on 2 cores)."""
    from .dataset import BuildConfig, build_dataset

    if people < 0:
        raise typer.BadParameter(f"--people must be 0 or more, got {people}")
    out.parent.mkdir(parents=True, exist_ok=True)
    cfg = BuildConfig(
        recordings_per_mould=recordings_per_mould,
        heldout_recordings=heldout_recordings,
        frames=frames,
        points=points,
        resolution_scale=resolution_scale,
        seed=seed,
        people=people,
    )
    with _bar("building") as bar:
        task = bar.add_task("", total=1)
        report = build_dataset(out, cfg, lambda d, t, w: bar.update(task, completed=d, total=t, description=w))
    typer.echo(json.dumps(asdict(report), indent=2))


def train_command(
    dataset: Annotated[Path, typer.Argument(help="HDF5 dataset")] = Path("runs/learning/dataset.h5"),
    out: Annotated[Path, typer.Option(help="checkpoint to write")] = Path("runs/learning/edgeconv.pt"),
    arch: Annotated[
        str,
        typer.Option(help="flow (flow embedding over 4 frames) | rigid-flow (rigid baseline + SE(3) head + residual flow; needs --mould)"),
    ] = "flow",
    extractor: Annotated[str, typer.Option(help="edgeconv | pointnet2 | convpoint")] = "edgeconv",
    mould: Annotated[bool, typer.Option(help="the 'M' variant: the mould's CAD cloud as input")] = False,
    steps: int = 500,
    batch: int = 4,
    lr: float = 1e-3,
    lr_schedule: Annotated[str, typer.Option(help="constant | cosine (warm-up, then cosine to 0)")] = "cosine",
    warmup_steps: int = 20,
    seed: int = 0,
    threads: int = 1,
    alpha: Annotated[float, typer.Option(help="Chamfer weight")] = 1.0,
    beta: Annotated[float, typer.Option(help="EMD weight")] = 0.02,
    correspondence: Annotated[
        float, typer.Option(help="weight of a per-point loss on the simulator's true tool motion (0: the paper's loss)")
    ] = 100.0,
    unroll: Annotated[int, typer.Option(help="frames rolled out per training window, the model's predictions fed back (1: one-step)")] = 2,
    device: Annotated[str, typer.Option(help="cpu | cuda (cuda: bfloat16 mixed precision); under torchrun, data-parallel")] = "cpu",
) -> None:
    """Train a motion predictor (α·CD + β·EMD [+ correspondence], rolled out ``unroll`` frames)."""
    import torch

    from .models import ModelConfig
    from .models.extractors import EXTRACTORS
    from .models.predictor import ARCHS
    from .train import DEVICES, Parallel, TrainConfig, resolve_device, train

    if extractor not in EXTRACTORS:
        raise typer.BadParameter(f"extractor must be one of {sorted(EXTRACTORS)}, got {extractor!r}")
    if arch not in ARCHS:
        raise typer.BadParameter(f"--arch must be one of {list(ARCHS)}, got {arch!r}")
    if arch == "rigid-flow" and not mould:
        raise typer.BadParameter("--arch rigid-flow needs the mould's CAD cloud: add --mould")
    if device not in DEVICES:
        raise typer.BadParameter(f"--device must be one of {list(DEVICES)}, got {device!r}")
    try:
        resolve_device(device, Parallel.from_env())
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None
    torch.set_num_threads(threads)
    cfg = TrainConfig(
        ModelConfig(extractor, mould, arch=arch),
        steps=steps,
        batch=batch,
        lr=lr,
        lr_schedule=lr_schedule,
        warmup_steps=warmup_steps,
        alpha=alpha,
        beta=beta,
        seed=seed,
        correspondence=correspondence,
        unroll=unroll,
    )
    with _bar("training") as bar:
        task = bar.add_task("", total=steps)
        report = train(dataset, out, cfg, lambda s, t, loss: bar.update(task, completed=s, description=f"loss {loss:.3g} m²"), device)
    if Parallel.from_env().rank != 0:
        return
    typer.echo(f"{report.model}: {report.parameters} parameters, {report.steps} steps in {report.seconds:.0f} s → {out}")
    typer.echo(
        "val one-step CD [mm²] by step (step 0 = the untrained model: the identity; for rigid-flow the rigid baseline): "
        + ", ".join(f"{s}: {v * 1e6:.2f}" for s, v in report.val_chamfer)
    )
    typer.echo("val one-step tool end-point error [mm] by step: " + ", ".join(f"{s}: {v * 1e3:.2f}" for s, v in report.val_epe))


def evaluate_command(
    checkpoints: Annotated[list[Path], typer.Argument(help="trained checkpoints")],
    dataset: Annotated[Path, typer.Option(help="HDF5 dataset")] = Path("runs/learning/dataset.h5"),
    out: Annotated[Path, typer.Option(help="folder for results.md and results.png")] = Path("runs/learning/eval"),
    stride: int = 4,
    threads: int = 1,
    ship_to: Annotated[
        Path | None,
        typer.Option(
            help="ship the (single) checkpoint to this folder with its card: the commands that made it, "
            "configs, sha256, these figures and a rebuildable subset's"
        ),
    ] = None,
    strokes: Annotated[
        bool,
        typer.Option(
            help="also the stroke seeds at every held-out touchdown against the expert's (direction within 20°, "
            "travel within 25 % over 10 frames); needs a build that records styles"
        ),
    ] = False,
) -> None:
    """CD, EMD and tool end-point error per horizon (1, 5, 10) on the held-out mould, beside the
    identity, constant-velocity, rigid-motion (ICP) and resampling-floor baselines; writes a markdown table and a PNG."""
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
    if strokes:
        from .strokes import evaluate_touchdowns
        from .strokes import markdown as strokes_markdown

        try:
            seeds = evaluate_touchdowns(dataset, models)
        except ValueError as exc:
            typer.echo(f"error: --strokes: {exc}", err=True)
            raise typer.Exit(2) from None
        seeds_table = strokes_markdown(seeds)
        (out / "strokes.md").write_text(seeds_table)
        (out / "strokes.json").write_text(json.dumps(asdict(seeds), indent=2) + "\n")
        typer.echo("\n" + seeds_table + f"\n{seeds.seconds:.0f} s; written to {out}/strokes.md")
    if ship_to is not None:
        if len(checkpoints) != 1:
            raise typer.BadParameter("--ship-to ships one checkpoint; name exactly one")
        _ship(checkpoints[0], dataset, ship_to, res, models, stride, threads, out)


def _ship(checkpoint: Path, dataset: Path, dest: Path, res, models: dict, stride: int, threads: int, out: Path) -> None:
    """Card + copy of ``checkpoint`` in ``dest``: the figures just measured, renamed "shipped", and
    the first held-out recordings' own evaluation with their sha256 (a test rebuilds and re-checks)."""
    import h5py
    import torch

    from .dataset import build_command
    from .evaluate import EvalConfig, reproducible_subset
    from .predictors import ship
    from .train import load_config, train_command

    ((key, model),) = models.items()
    evaluation = {
        k: ({("shipped" if m == key else m): v for m, v in d.items()} if isinstance(d, dict) else d) for k, d in asdict(res).items()
    }
    evaluation["eval_config"] = asdict(EvalConfig(stride=stride))
    evaluation["reproduce"] = reproducible_subset(dataset, model, EvalConfig(stride=stride))
    with h5py.File(dataset, "r") as f:
        build_cfg = json.loads(f.attrs["config"])
    trained_threads = torch.load(checkpoint, map_location="cpu", weights_only=True).get("threads", 1)
    commands = [
        build_command(build_cfg, dataset),
        train_command(load_config(checkpoint), dataset, checkpoint, trained_threads),
        (f"drapecell evaluate {checkpoint} --dataset {dataset} --out {out} --stride {stride} --threads {threads} --ship-to {dest}"),
    ]
    entry = ship(checkpoint, dataset, dest, checkpoint.stem, commands, evaluation)
    typer.echo(f"shipped {entry.checkpoint} with its card {entry.card_path}")


@dataset_app.command("people")
def people_command(dataset: Annotated[Path, typer.Argument(help="HDF5 dataset written by `dataset build`")]) -> None:
    """Who made the recordings and how they differ: one row per person (speed, pressing depth,
    pauses, hesitations, edge direction, lane order, marker detection)."""
    from ..errors import DrapecellError
    from .people_report import markdown_table, people_rows

    try:
        rows = people_rows(dataset)
    except DrapecellError as exc:  # one line and exit 2, as every drapecell command reports a user error
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    if not rows:
        typer.echo(f"{dataset}: no simulated recording with a recorded style (nothing to report)")
        return
    typer.echo(markdown_table(rows), nl=False)


@dataset_app.command("import")
def import_command(
    recording: Annotated[Path, typer.Argument(help="RealSense recording (.db3; old .bag)")],
    dataset: Annotated[Path, typer.Option(help="HDF5 dataset to append to (created if missing)")],
    mould: Annotated[str, typer.Option(help="the mould filmed (an example mould, or one the dataset holds)")],
    tool: Annotated[str, typer.Option(help="the tool used: squeegee | roller | stamp | combined")],
    camera_pose: Annotated[
        str, typer.Option(help="the depth camera in the mould frame: x,y,z in m, roll,pitch,yaw in degrees (fixed axes)")
    ],
    split: Annotated[str, typer.Option(help="train | val | test | heldout")] = "train",
    points: Annotated[int | None, typer.Option(help="M for a new file (default 512); an existing file keeps its own")] = None,
    recording_id: Annotated[str | None, typer.Option("--id", help="recording id (default real_<file stem>)")] = None,
) -> None:
    """Append a real RealSense recording, preprocessed like the sim's, as one recording (no
    ground-truth tool motion; the tool's ArUco marker gives its pose where it is seen)."""
    from ..errors import DrapecellError
    from .recordings import import_recording, parse_pose

    try:
        with _bar("importing") as bar:
            task = bar.add_task("", total=None)
            report = import_recording(
                recording,
                dataset,
                mould=mould,
                tool=tool,
                T_world_camera=parse_pose(camera_pose),
                split=split,
                points=points,
                recording_id=recording_id,
                progress=lambda d, w: bar.update(task, completed=d, description=w),
            )
    except DrapecellError as exc:  # one line and exit 2, as every drapecell command reports a user error
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(2) from None
    typer.echo(json.dumps(asdict(report), indent=2))
