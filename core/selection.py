"""What a tool selector returns: one decision per feature, each with the checks behind it.

Selectors are plugins (``drapecell_register_tool_selectors``); a selector offers ``name`` and
``select(features, tools, material)``. Every decision names its tool (or ``human``) and the
reasons, so a person can see why the robot will or will not drape each region.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

HUMAN = "human"


@dataclass
class Check:
    """One rule applied to one feature and tool: passed or not, with the numbers."""

    rule: str
    passed: bool
    detail: str

    def as_dict(self) -> dict:
        return {"rule": self.rule, "passed": self.passed, "detail": self.detail}


@dataclass
class Decision:
    feature_id: str
    feature_kind: str
    tool: str  # a tool name, or "human"
    tool_kind: str  # squeegee | roller | stamp | suction_grid | human
    reason: str
    checks: list[Check] = field(default_factory=list)
    alternative: str | None = None  # e.g. the combined tool's face that could do it too
    # A selector that weighs several sources says what each thought (e.g. {"rules": "stamp",
    # "predictor": "squeegee", "agree": False, "scores": {...}}); None for single-source selectors.
    opinions: dict[str, Any] | None = None

    def as_dict(self) -> dict:
        d = {
            "feature": self.feature_id,
            "feature_kind": self.feature_kind,
            "tool": self.tool,
            "tool_kind": self.tool_kind,
            "reason": self.reason,
            "alternative": self.alternative,
            "checks": [c.as_dict() for c in self.checks],
        }
        if self.opinions is not None:
            d["opinions"] = self.opinions
        return d


@dataclass
class Selection:
    selector: str
    decisions: list[Decision]
    notes: list[str] = field(default_factory=list)

    def for_feature(self, feature_id: str) -> Decision:
        return next(d for d in self.decisions if d.feature_id == feature_id)

    def as_dict(self) -> dict:
        return {"selector": self.selector, "decisions": [d.as_dict() for d in self.decisions], "notes": self.notes}


class ToolSelector(Protocol):
    name: str

    def select(self, features: Any, tools: dict[str, Any], material: Any) -> Selection: ...
