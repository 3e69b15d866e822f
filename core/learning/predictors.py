"""A trained motion predictor as plugins offer it (``drapecell_register_predictors``): a checkpoint
and its card (a JSON file beside it that records how it was made and what it scored).

Plain data with lazy loading, so registering predictors costs no torch import.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class PredictorEntry:
    name: str
    checkpoint: Path  # torch checkpoint written by ``learning.train.train``
    card_path: Path  # JSON: commands, seed, dataset config, checkpoint sha256, figures

    def card(self) -> dict[str, Any]:
        return json.loads(self.card_path.read_text())

    def load(self):
        """The model, in eval mode (imports torch)."""
        from .train import load_model

        return load_model(self.checkpoint)


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def entries_in(folder: Path) -> list[PredictorEntry]:
    """Every ``<name>.pt`` with a ``<name>.json`` card in ``folder``."""
    return [PredictorEntry(p.stem, p, p.with_suffix(".json")) for p in sorted(Path(folder).glob("*.pt")) if p.with_suffix(".json").exists()]


def ship(checkpoint: Path, dataset: Path, dest: Path, name: str, commands: list[str], evaluation: dict[str, Any]) -> PredictorEntry:
    """Copy ``checkpoint`` to ``dest/<name>.pt`` and write its card beside it: the commands that made
    it, its train config and seed, the dataset's build config, its sha256 and ``evaluation``."""
    import shutil

    import h5py
    import torch

    dest.mkdir(parents=True, exist_ok=True)
    target = dest / f"{name}.pt"
    shutil.copyfile(checkpoint, target)
    ckpt = torch.load(target, map_location="cpu", weights_only=True)
    with h5py.File(dataset, "r") as f:
        data = {"config": json.loads(f.attrs["config"]), "split_rule": str(f.attrs["split_rule"]), "test_mould": str(f.attrs["test_mould"])}
    card = {
        "name": name,
        "commands": commands,
        "model": ckpt["model"],
        "train": json.loads(ckpt["train"]),
        "dataset": data,
        "sha256": sha256(target),
        "bytes": target.stat().st_size,
        "train_seconds": ckpt["seconds"],
        "val_chamfer_m2": ckpt["val_chamfer"],
        "heldout_evaluation": evaluation,
    }
    target.with_suffix(".json").write_text(json.dumps(card, indent=2) + "\n")
    return PredictorEntry(name, target, target.with_suffix(".json"))
