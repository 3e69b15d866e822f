"""The ``rules+spatula`` selector: the built-in rules, and the spatula for the sharp inside corners
they leave to the person."""

from __future__ import annotations

import math
from typing import Any

from drapecell.api import HUMAN, Check, Decision, EdgeFeature, PluginError, Selection, load_plugins

MAX_BEND_RAD = math.radians(100.0)  # a corner bent more than this is too tight for the blade's flanks


class SpatulaSelector:
    name = "rules+spatula"

    def __init__(self, rules: Any = None) -> None:
        self._rules = rules

    def rules(self) -> Any:
        """The built-in ``rules`` selector, found as any plugin's offer (the registry, not an import)."""
        if self._rules is None:
            offered = load_plugins().offered("tool_selector")
            if "rules" not in offered:
                raise PluginError(self.name, "needs the 'rules' tool selector")
            self._rules = offered["rules"]
        return self._rules

    def select(self, features, tools: dict, material) -> Selection:
        base = self.rules().select(features, tools, material)
        spatulas = [t for t in tools.values() if getattr(t, "kind", None) == "spatula"]
        by_id = {f.id: f for f in features.all()}
        decisions = []
        for d in base.decisions:
            feature = by_id[d.feature_id]
            if d.tool == HUMAN and spatulas and isinstance(feature, EdgeFeature) and feature.kind == "inside" and feature.sharp:
                checks = [
                    Check("corner is sharp", True, "no fillet resolved: no roller reaches its bottom"),
                    Check(
                        "blade fits the corner",
                        feature.bend_angle_rad <= MAX_BEND_RAD,
                        f"bend {math.degrees(feature.bend_angle_rad):.0f}° vs {math.degrees(MAX_BEND_RAD):.0f}° at most",
                    ),
                ]
                if all(c.passed for c in checks):
                    tool = spatulas[0]
                    d = Decision(
                        d.feature_id, d.feature_kind, tool.name, "spatula", "spatula: " + "; ".join(c.detail for c in checks), checks
                    )
            decisions.append(d)
        human = [d.feature_id for d in decisions if d.tool == HUMAN]
        return Selection(self.name, decisions, ([f"for the human: {', '.join(human)}"] if human else []))
