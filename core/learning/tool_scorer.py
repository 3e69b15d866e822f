"""A learned tool scorer as plugins offer it (``drapecell_register_tool_scorers``).

It answers the two questions a tool selector asks of the learned predictor for a region of a
mould: ``tool_scores(region)`` (a softmax over squeegee, roller and stamp from the tool
classifier) and ``propose_motion(region)`` (the shipped motion predictor rolled out from the
tool's start scene). Plain data with lazy loading: registering costs no torch import.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .predictors import PredictorEntry
from .regions import Region


@dataclass
class ToolScorerEntry:
    name: str
    checkpoint: Path  # written by ``tool_choice.train_tool_classifier``
    card_path: Path  # JSON: command, seed, data, sha256, figures
    motion: PredictorEntry | None = None  # the flow predictor that proposes the motion
    _model: Any = field(default=None, init=False, repr=False)
    _motion_model: Any = field(default=None, init=False, repr=False)

    def card(self) -> dict[str, Any]:
        return json.loads(self.card_path.read_text())

    def load(self):
        """The tool classifier, in eval mode (imports torch; loaded once)."""
        if self._model is None:
            from .tool_choice import load_tool_classifier

            self._model = load_tool_classifier(self.checkpoint)
        return self._model

    def score_regions(self, regions: Sequence[Region]) -> np.ndarray:
        """N × 3 scores in ``tool_choice.TOOL_KINDS`` order, each row summing to 1."""
        from .tool_choice import scores

        return scores(self.load(), list(regions))

    def tool_scores(self, region: Region) -> dict[str, float]:
        """Tool kind → score for one region (they sum to 1)."""
        from .tool_choice import TOOL_KINDS

        return {k: float(v) for k, v in zip(TOOL_KINDS, self.score_regions([region])[0])}

    def propose_motion(self, region: Region, tool_kind: str | None = None, horizon: int = 10):
        """The motion predictor's rollout for ``tool_kind`` (default: the best-scoring tool) on
        ``region`` (``motion_proposal.ProposedMotion``); raises when no motion predictor is set."""
        from .motion_proposal import propose_motion

        if self.motion is None:
            raise ValueError(f"tool scorer {self.name!r} has no motion predictor to propose a motion with")
        if self._motion_model is None:
            self._motion_model = self.motion.load()
        if tool_kind is None:
            s = self.tool_scores(region)
            tool_kind = max(s, key=s.get)
        data = self.motion.card()["dataset"]["config"]
        return propose_motion(
            self._motion_model,
            region,
            tool_kind,
            horizon,
            points=data["points"],
            resolution_scale=data["resolution_scale"],
            voxel_m=data["voxel_m"],
            seed=data["seed"],
        )
