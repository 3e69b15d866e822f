"""Tool scores per region, learned from the expert's tool-choice demonstrations.

The classifier is an EdgeConv encoder (``models.extractors.EdgeConvNet``, the motion predictor's
own feature extractor) over a region's mould cloud — xyz relative to the region's centre in units
of the region radius, with the surface normal as the point feature — max- and mean-pooled, and a
small MLP with a softmax over the tool kinds the demonstrations use (squeegee, roller, stamp).

Labels are the expert's choices (``tool_expert.expert_tool``) on regions of the training moulds;
the held-out mould (the dome) is never seen. Each training step draws a batch of regions, each
turned about the vertical by its own random angle (the moulds sit in a fixed place; the vertical
matters — slope is part of the choice — but the heading must not) with fresh points drawn from the
region's surface. The classes are weighted by their inverse frequency, so the many squeegee margins
do not drown the rest. Default training (800 steps): about 2–3 minutes on 2 CPU cores.
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
from torch import nn

from .demos import TEST_MOULD, TRAIN_MOULDS
from .models.common import mlp
from .models.extractors import EdgeConvNet
from .regions import (
    REGION_POINTS,
    REGION_RADIUS_M,
    MouldSurface,
    Region,
    mould_regions,
    regions_of,
)
from .tool_expert import LaminatorPrefs, expert_tool

TOOL_KINDS = ("squeegee", "roller", "stamp")


@dataclass
class ClassifierConfig:
    width: int = 64
    k: int = 16
    points: int = REGION_POINTS


@dataclass
class ToolTrainConfig:
    model: ClassifierConfig = field(default_factory=ClassifierConfig)
    moulds: tuple[str, ...] = TRAIN_MOULDS
    spacing_m: float = 0.03  # region centres this far apart on the training moulds
    surface_seeds: int = 2  # independent surface samplings per mould (more point draws)
    steps: int = 800
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0


class ToolClassifier(nn.Module):
    """Region clouds B × K × 6 (xyz relative to the centre / region radius, unit normal) → logits B × 3."""

    def __init__(self, cfg: ClassifierConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg = cfg or ClassifierConfig()
        self.encoder = EdgeConvNet(3, widths=(32, cfg.width), out=cfg.width, k=cfg.k)
        self.head = nn.Sequential(mlp([2 * cfg.width, 64]), nn.Linear(64, len(TOOL_KINDS)))

    def forward(self, clouds: torch.Tensor) -> torch.Tensor:
        f = self.encoder(clouds[..., :3], clouds[..., 3:])
        return self.head(torch.cat([f.amax(1), f.mean(1)], -1))


def region_input(region: Region) -> np.ndarray:
    """K × 6: the region's points relative to its centre in region radii, and their normals."""
    pts = region.points.astype(np.float32).copy()
    pts[:, :3] = (pts[:, :3] - region.centre) / REGION_RADIUS_M
    return pts


def _turn(clouds: np.ndarray, angles: np.ndarray) -> np.ndarray:
    c, s = np.cos(angles), np.sin(angles)
    R = np.zeros((len(angles), 3, 3), np.float32)
    R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = c, -s, s, c, 1.0
    out = clouds.copy()
    out[..., :3] = np.einsum("bij,bkj->bki", R, clouds[..., :3])
    out[..., 3:] = np.einsum("bij,bkj->bki", R, clouds[..., 3:])
    return out


def scores(model: ToolClassifier, regions: Sequence[Region]) -> np.ndarray:
    """N × 3 softmax scores (rows sum to 1) in ``TOOL_KINDS`` order; deterministic."""
    if not regions:
        return np.zeros((0, len(TOOL_KINDS)))
    x = torch.from_numpy(np.stack([region_input(r) for r in regions]))
    with torch.no_grad():
        return torch.softmax(model.eval()(x), -1).double().numpy()


@dataclass
class LabelledRegions:
    regions: list[Region]
    labels: np.ndarray  # index into TOOL_KINDS
    surfaces: dict[str, MouldSurface]  # to draw fresh points during training


def training_regions(cfg: ToolTrainConfig, prefs: LaminatorPrefs = LaminatorPrefs()) -> LabelledRegions:
    """Regions of the training moulds, labelled with the expert's tool (the demonstrations)."""
    from ..geometry.features import extract_features
    from .demos import load_mould

    regions, surfaces = [], {}
    for name in cfg.moulds:
        if name == TEST_MOULD:
            raise ValueError(f"{TEST_MOULD!r} is the held-out mould: it must not be trained on")
        mesh = load_mould(name)
        features = extract_features(mesh)
        for s in range(cfg.surface_seeds):
            surface = MouldSurface(mesh, cfg.seed * 100 + s)
            surfaces[f"{name}#{s}"] = surface
            for r in regions_of(mesh, features, name, cfg.spacing_m, cfg.seed * 100 + s, surface):
                r.mould = f"{name}#{s}"
                regions.append(r)
    labels = np.array([TOOL_KINDS.index(expert_tool(r, prefs)[0]) for r in regions])
    return LabelledRegions(regions, labels, surfaces)


@dataclass
class ToolTrainReport:
    path: str
    regions: int
    label_counts: dict[str, int]
    parameters: int
    seconds: float
    loss: list[float]
    train_accuracy: float


def train_tool_classifier(
    out: str | Path, cfg: ToolTrainConfig | None = None, progress: Callable[[int, int, float], None] = lambda s, t, loss: None
) -> ToolTrainReport:
    """Train on the training moulds' regions and save ``out`` (weights, configs, label counts)."""
    cfg = cfg or ToolTrainConfig()
    started = time.perf_counter()
    data = training_regions(cfg)
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    model = ToolClassifier(cfg.model)
    counts = np.bincount(data.labels, minlength=len(TOOL_KINDS)).astype(float)
    weight = torch.tensor(counts.sum() / np.maximum(counts, 1.0) / len(TOOL_KINDS), dtype=torch.float32)
    loss_fn = nn.CrossEntropyLoss(weight=weight)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    losses = []
    for step in range(1, cfg.steps + 1):
        pick = rng.integers(0, len(data.regions), cfg.batch)
        clouds = []
        for i in pick:
            r = data.regions[int(i)]
            pts = data.surfaces[r.mould].cloud(r.centre, rng, cfg.model.points)
            pts[:, :3] = (pts[:, :3] - r.centre) / REGION_RADIUS_M
            clouds.append(pts.astype(np.float32))
        x = torch.from_numpy(_turn(np.stack(clouds), rng.uniform(0, 2 * np.pi, cfg.batch)))
        model.train()
        loss = loss_fn(model(x), torch.from_numpy(data.labels[pick]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        progress(step, cfg.steps, losses[-1])
    model.eval()
    train_acc = float((scores(model, data.regions).argmax(1) == data.labels).mean())
    label_counts = {k: int(c) for k, c in zip(TOOL_KINDS, counts)}
    seconds = time.perf_counter() - started
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    torch.save(
        {
            "model": asdict(cfg.model),
            "state_dict": model.state_dict(),
            "classes": list(TOOL_KINDS),
            "train": json.dumps(asdict(cfg)),
            "label_counts": label_counts,
            "regions": len(data.regions),
            "train_accuracy": train_acc,
            "seconds": seconds,
        },
        out,
    )
    return ToolTrainReport(
        str(out), len(data.regions), label_counts, sum(p.numel() for p in model.parameters()), seconds, losses, train_acc
    )


def load_tool_classifier(path: str | Path) -> ToolClassifier:
    ckpt = torch.load(path, map_location="cpu", weights_only=True)
    if tuple(ckpt["classes"]) != TOOL_KINDS:
        raise ValueError(f"{path} scores {ckpt['classes']}, this code expects {list(TOOL_KINDS)}")
    model = ToolClassifier(ClassifierConfig(**ckpt["model"]))
    model.load_state_dict(ckpt["state_dict"])
    return model.eval()


# --- accuracy ------------------------------------------------------------------------------------


def accuracy(truth: Sequence[str], predicted: Sequence[str]) -> float:
    """Share of regions where ``predicted`` names the expert's tool kind (``human`` or the suction
    grid never match: the expert always used a hand tool)."""
    if len(truth) != len(predicted):
        raise ValueError(f"{len(truth)} truths vs {len(predicted)} predictions")
    return float(np.mean([t == p for t, p in zip(truth, predicted)])) if truth else float("nan")


@dataclass
class ToolEvaluation:
    mould: str
    regions: int
    truth_counts: dict[str, int]
    accuracy: dict[str, float]  # method → share of regions
    by_feature: dict[str, dict[str, float]]  # feature id → method → share
    chosen_counts: dict[str, dict[str, int]]  # method → tool kind → regions
    disagreements: list[str]  # features where the rules and the predictor disagree
    seconds: float = 0.0


def evaluate_tool_choice(
    mould: str, rules, combined, tools: dict, material, scorer, spacing_m: float = 0.05, seed: int = 0
) -> ToolEvaluation:
    """Tool-choice accuracy per region on ``mould`` for the rules, the predictor alone and both.

    * rules: the rule selector's tool for the region's feature;
    * predictor: the highest-scoring tool kind for the region;
    * rules + predictor: the combined selector's choice for the region (the best-scoring tool the
      rules allow on its feature; ``human`` when they allow none).
    """
    started = time.perf_counter()
    mesh, features, regions = mould_regions(mould, spacing_m, seed)
    truth = [expert_tool(r)[0] for r in regions]
    rule_sel = rules.select(features, tools, material)
    rule_kind = {d.feature_id: d.tool_kind for d in rule_sel.decisions}
    s = scorer.score_regions(regions)
    methods = {
        "rules": [rule_kind[r.feature_id] for r in regions],
        "predictor": [TOOL_KINDS[i] for i in s.argmax(1)],
        "rules + predictor": combined.region_choices(features, regions, s, tools, material),
    }
    by_feature: dict[str, dict[str, float]] = {}
    for fid in dict.fromkeys(r.feature_id for r in regions):
        idx = [i for i, r in enumerate(regions) if r.feature_id == fid]
        by_feature[fid] = {m: accuracy([truth[i] for i in idx], [p[i] for i in idx]) for m, p in methods.items()}
    sel = combined.select(features, tools, material, mesh=mesh, regions=regions, region_scores=s)
    return ToolEvaluation(
        mould,
        len(regions),
        dict(Counter(truth)),
        {m: accuracy(truth, p) for m, p in methods.items()},
        by_feature,
        {m: dict(Counter(p)) for m, p in methods.items()},
        [d.feature_id for d in sel.decisions if d.opinions and not d.opinions.get("agree", True)],
        time.perf_counter() - started,
    )


def markdown_table(ev: ToolEvaluation) -> str:
    """The accuracy table: overall and per feature, with what each method chose."""
    methods = list(ev.accuracy)
    lines = [
        f"Tool choice on {ev.mould} ({ev.regions} regions; expert's tools: "
        + ", ".join(f"{k} {v}" for k, v in sorted(ev.truth_counts.items()))
        + ")",
        "",
        "| method | accuracy | " + " | ".join(ev.by_feature) + " | chose |",
        "|---|---|" + "---|" * len(ev.by_feature) + "---|",
    ]
    for m in methods:
        chose = ", ".join(f"{k} {v}" for k, v in sorted(ev.chosen_counts[m].items()))
        lines.append(f"| {m} | {ev.accuracy[m]:.1%} | " + " | ".join(f"{ev.by_feature[f][m]:.0%}" for f in ev.by_feature) + f" | {chose} |")
    lines += ["", "rules and predictor disagree on: " + (", ".join(ev.disagreements) or "nothing")]
    return "\n".join(lines) + "\n"
