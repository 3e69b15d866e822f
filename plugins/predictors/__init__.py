"""The shipped motion-predictor checkpoints (``checkpoints/<name>.pt`` + ``<name>.json`` card).

Each was trained by ``drapecell train`` on a dataset from ``drapecell dataset build``; the card
records both commands, the seed, the dataset's configuration and the checkpoint's sha256, and
the held-out evaluation it got. ``tests/learning/test_shipped_predictor.py`` re-evaluates it.
"""

from __future__ import annotations

from pathlib import Path

from drapecell.core.hookspecs import hookimpl
from drapecell.core.learning.predictors import PredictorEntry, entries_in

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"


@hookimpl
def drapecell_register_predictors() -> list[PredictorEntry]:
    return entries_in(CHECKPOINTS)
