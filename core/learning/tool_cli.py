"""``drapecell tools train / evaluate / ship / propose``: the learned tool choice, end to end.

Heavy imports (torch, open3d) happen inside the commands, so registering them costs nothing.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict
from pathlib import Path
from typing import Annotated

import typer

tools_app = typer.Typer(no_args_is_help=True, help="Tool choice from the learned predictor.")

DEFAULT_CKPT = Path("runs/learning/tool_classifier.pt")


def _evaluate(checkpoint: Path, mould: str, spacing_m: float, seed: int):
    from drapecell.plugins.selector_learned import RulesPredictorSelector

    from ..materials import Material
    from ..plugins import load_plugins
    from .tool_choice import evaluate_tool_choice
    from .tool_scorer import ToolScorerEntry

    host = load_plugins()
    tools = host.offered("tool")
    rules = host.offered("tool_selector")["rules"]
    scorer = ToolScorerEntry(checkpoint.stem, checkpoint, checkpoint.with_suffix(".json"))
    return evaluate_tool_choice(mould, rules, RulesPredictorSelector(scorer), tools, Material(), scorer, spacing_m, seed)


@tools_app.command("train")
def train(
    out: Annotated[Path, typer.Option(help="checkpoint to write")] = DEFAULT_CKPT,
    steps: int = 800,
    batch: int = 32,
    spacing: Annotated[float, typer.Option(help="region spacing [m]")] = 0.03,
    seed: int = 0,
    threads: int = 1,
) -> None:
    """Train the tool classifier on the training moulds' regions, labelled with the expert's tools
    (800 steps: about 2–3 minutes on 2 cores)."""
    import torch

    from .tool_choice import ToolTrainConfig, train_tool_classifier

    torch.set_num_threads(threads)
    cfg = ToolTrainConfig(steps=steps, batch=batch, spacing_m=spacing, seed=seed)
    report = train_tool_classifier(out, cfg)
    typer.echo(
        f"{report.regions} regions {report.label_counts}, {report.parameters} parameters, {steps} steps in "
        f"{report.seconds:.0f} s, training-mould accuracy {report.train_accuracy:.1%} → {out}"
    )


@tools_app.command("evaluate")
def evaluate(
    checkpoint: Annotated[Path, typer.Argument(help="tool classifier checkpoint")] = DEFAULT_CKPT,
    mould: Annotated[str, typer.Option(help="example mould to score (default: the held-out one)")] = "dome",
    out: Annotated[Path, typer.Option(help="folder for tools.md and tools.json")] = Path("runs/learning/tools_eval"),
    spacing: Annotated[float, typer.Option(help="region spacing [m]")] = 0.05,
    seed: int = 0,
    threads: int = 1,
) -> None:
    """Tool-choice accuracy per region on the held-out mould for the rules, the predictor and both;
    writes a markdown table."""
    import torch

    from .tool_choice import markdown_table

    torch.set_num_threads(threads)
    ev = _evaluate(checkpoint, mould, spacing, seed)
    out.mkdir(parents=True, exist_ok=True)
    table = markdown_table(ev)
    (out / "tools.md").write_text(table)
    (out / "tools.json").write_text(json.dumps(asdict(ev), indent=2) + "\n")
    typer.echo(table + f"\n{ev.seconds:.0f} s; written to {out}/tools.md")


@tools_app.command("ship")
def ship(
    checkpoint: Annotated[Path, typer.Argument(help="tool classifier checkpoint")] = DEFAULT_CKPT,
    name: str = "tool_classifier",
    motion_predictor: str = "edgeconv_M",
    threads: int = 1,
) -> None:
    """Copy the checkpoint into plugins/predictors/tool_checkpoints and write its card (commands,
    seed, data, sha256, held-out accuracy)."""
    import shutil

    import torch
    from drapecell.plugins.predictors import TOOL_CHECKPOINTS

    from .predictors import sha256

    torch.set_num_threads(threads)
    TOOL_CHECKPOINTS.mkdir(parents=True, exist_ok=True)
    target = TOOL_CHECKPOINTS / f"{name}.pt"
    shutil.copyfile(checkpoint, target)
    ckpt = torch.load(target, map_location="cpu", weights_only=True)
    train_cfg = json.loads(ckpt["train"])
    ev = _evaluate(target, "dome", 0.05, 0)
    card = {
        "name": name,
        "commands": [
            f"drapecell tools train --out {checkpoint} --steps {train_cfg['steps']} --seed {train_cfg['seed']}",
            f"drapecell tools evaluate {checkpoint}",
            f"drapecell tools ship {checkpoint}",
        ],
        "model": ckpt["model"],
        "classes": ckpt["classes"],
        "train": train_cfg,
        "data": {
            "train_moulds": train_cfg["moulds"],
            "test_mould": "dome",
            "regions": ckpt["regions"],
            "label_counts": ckpt["label_counts"],
            "labels": "tool_expert.expert_tool on regions of the training moulds (the expert's tool-choice demonstrations)",
        },
        "train_seconds": ckpt["seconds"],
        "train_accuracy": ckpt["train_accuracy"],
        "sha256": sha256(target),
        "bytes": target.stat().st_size,
        "motion_predictor": motion_predictor,
        "heldout_evaluation": {
            "mould": ev.mould,
            "spacing_m": 0.05,
            "seed": 0,
            "regions": ev.regions,
            "truth_counts": ev.truth_counts,
            "accuracy": ev.accuracy,
            "by_feature": ev.by_feature,
            "disagreements": ev.disagreements,
        },
    }
    target.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    typer.echo(f"{target} ({card['bytes']} bytes), held-out accuracy " + ", ".join(f"{m} {a:.1%}" for m, a in ev.accuracy.items()))


@tools_app.command("propose")
def propose(
    mould: Annotated[str, typer.Argument(help="example mould")] = "dome",
    feature: Annotated[str, typer.Option(help="feature id (drapecell analyze lists them)")] = "area-0",
    region: Annotated[int, typer.Option(help="region index on the feature")] = 0,
    tool: Annotated[str | None, typer.Option(help="tool kind (default: the best-scoring)")] = None,
    horizon: int = 10,
    threads: int = 1,
) -> None:
    """The shipped scorer's tool scores and proposed motion for one region of a mould."""
    import torch

    from ..plugins import load_plugins
    from .regions import mould_regions

    torch.set_num_threads(threads)
    started = time.perf_counter()
    scorers = load_plugins().offered("tool_scorer")
    if not scorers:
        raise typer.BadParameter("no tool scorer installed")
    scorer = next(iter(scorers.values()))
    _, _, regions = mould_regions(mould)
    try:
        r = next(x for x in regions if x.id == f"{feature}/{region}")
    except StopIteration:
        raise typer.BadParameter(f"no region {feature}/{region} on {mould}") from None
    doc = {
        "scores": scorer.tool_scores(r),
        "motion": scorer.propose_motion(r, tool, horizon).as_dict(),
        "seconds": time.perf_counter() - started,
    }
    typer.echo(json.dumps(doc, indent=1))
