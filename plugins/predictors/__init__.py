"""The shipped motion-predictor checkpoints (``checkpoints/<name>.pt`` + ``<name>.json`` card),
and the shipped tool scorer (``tool_checkpoints/<name>.pt`` + card).

Each motion predictor was trained by ``drapecell train`` on a dataset from ``drapecell dataset build``;
the card records both commands, the seed, the dataset's configuration and the checkpoint's sha256,
and the held-out evaluation it got. ``tests/learning/test_shipped_predictor.py`` re-evaluates it.
The tool classifier was trained by ``drapecell tools train`` (its card says how and what it
scored); it proposes motions with the motion predictor named in its card.
``tests/learning/test_tool_choice.py`` re-checks it on freshly built held-out regions.
"""

from __future__ import annotations

import json
from pathlib import Path

from drapecell.api import PredictorEntry, ToolScorerEntry, entries_in, hookimpl

CHECKPOINTS = Path(__file__).resolve().parent / "checkpoints"
TOOL_CHECKPOINTS = Path(__file__).resolve().parent / "tool_checkpoints"


@hookimpl
def drapecell_register_predictors() -> list[PredictorEntry]:
    return entries_in(CHECKPOINTS)


def tool_scorer_entries() -> list[ToolScorerEntry]:
    """Every ``tool_checkpoints/<name>.pt`` with a card, paired with the motion predictor its card names."""
    motion = {e.name: e for e in entries_in(CHECKPOINTS)}
    out = []
    for pt in sorted(TOOL_CHECKPOINTS.glob("*.pt")):
        card = pt.with_suffix(".json")
        if card.exists():
            out.append(ToolScorerEntry(pt.stem, pt, card, motion.get(json.loads(card.read_text()).get("motion_predictor", ""))))
    return out


@hookimpl
def drapecell_register_tool_scorers() -> list[ToolScorerEntry]:
    return tool_scorer_entries()
