"""Feature planners: how a tool kind drapes one feature, registered per tool kind.

``auto_drape`` knows no tool kind by name: for each feature the selector gives the mounted tool,
it looks up the planner of that face's kind (``drapecell_register_feature_planners``) and asks it
for the feature's strokes. The built-in squeegee, roller, stamp and suction grid register their
planners through the same hook a third-party tool kind uses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import PlanningError

# plan(ws, face, feature, q_now, *, force_n, skill, skipped=None) -> list[Stroke]
StrokePlanner = Callable[..., list]
# finish(ws, face, feature, missed_points, q_now, *, force_n, skill, failed) -> list[Stroke]
AreaFinisher = Callable[..., list]


@dataclass(frozen=True)
class FeaturePlanner:
    """What one tool kind offers ``auto_drape``.

    ``tool_kind``: the ``kind`` of the tool face it plans for (``"squeegee"``, a plugin's
    ``"spatula"``); one planner per kind. ``feature_kinds``: the feature kinds it drapes
    (``EdgeFeature.kind``: ``outside``/``inside``; ``AreaFeature.kind``: ``flat``,
    ``single_curved``, ``double_curved``); a feature of another kind given to this tool is reported,
    not planned. ``plan(ws, face, feature, q_now, *, force_n, skill, skipped=None)`` returns the
    feature's strokes (``drapecell.api.Stroke``) planned from joint state ``q_now``, each checked by
    ``plan_stroke``; it raises ``PlanningError`` when the feature cannot be draped. When ``skipped``
    is a list, parts the planner leaves out are named in it instead of failing (the same tool's
    ``finisher`` face does them). ``default_force_n``: the pressing force [N] when the recipe
    names none. ``planning_tcp(spec)``: the 4 × 4 planning TCP in the face's TCP frame, when the
    planner plans another point than the face's TCP (the stamp's roll axis); None = the face TCP.
    ``finisher`` / ``finish_area``: the face kind that finishes what ``plan`` skipped on areas of
    ``finish_feature_kinds``, and how it plans its passes. ``plan_ply(ctx, tool, decisions)`` /
    ``execute_ply(plan, cell, control)``: a tool that drapes a whole ply at once (the suction
    grid) instead of strokes.
    """

    tool_kind: str
    feature_kinds: tuple[str, ...]
    plan: StrokePlanner | None = None
    default_force_n: float = 25.0
    planning_tcp: Callable[[Any], np.ndarray] | None = None
    finisher: str | None = None
    finish_feature_kinds: tuple[str, ...] = ()
    finish_area: AreaFinisher | None = None
    plan_ply: Callable[..., Any] | None = None
    execute_ply: Callable[..., Any] | None = None

    def __post_init__(self) -> None:
        if not self.tool_kind:
            raise ValueError("a feature planner needs a tool_kind")
        if (self.plan is None) == (self.plan_ply is None):
            raise ValueError(f"feature planner {self.tool_kind!r}: give exactly one of plan (strokes) or plan_ply (a whole ply)")

    @property
    def name(self) -> str:
        """The registry key: one planner per tool kind."""
        return self.tool_kind


def planner_for(planners: dict[str, FeaturePlanner], kind: str, where: str) -> FeaturePlanner:
    """The planner of tool kind ``kind``; a PlanningError naming ``where`` and the known kinds if none."""
    planner = planners.get(kind)
    if planner is None:
        raise PlanningError(
            f"{where}: no feature planner for tool kind {kind!r} "
            f"(registered: {', '.join(sorted(planners)) or 'none'}); a tool plugin registers one "
            f"with drapecell_register_feature_planners"
        )
    return planner
