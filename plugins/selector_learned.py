"""The ``rules+predictor`` tool selector: the geometric rules as constraints, the learned tool
scores as the ranking.

The rules say two different things, and this selector keeps them apart:

* **what a tool cannot do** — the roller wider than the fillet, the stamp wider than the area or
  unable to roll off on its curvature, a straight tool leaving a curved edge by more than the
  contour tolerance, a double-curved ply that would shear past the material's locking angle. These
  are constraints: a tool they rule out is never chosen.
* **which tool the papers put on which feature kind** (squeegee on outside edges, roller on inside
  edges, stamp on areas). That is the rules' opinion, the same kind of thing the predictor gives;
  it is reported beside the predictor's, not enforced.

For each feature, the learned scorer (``drapecell_register_tool_scorers``) scores every region of
it; the feature's score is the mean over its regions, and the chosen tool is the best-scoring
one the constraints allow (``human`` when they allow none). A feature the rules give the suction
grid keeps it: the demonstrations never used the grid, so the predictor has no opinion on it.
Every decision says both opinions and whether they agree; the selection's notes list where they
disagree. The selector needs the mould's surface (``select(..., mesh=...)``; ``drapecell analyze``
passes it). Its first ``select`` loads the scorer's checkpoint (read once; the hook's "no I/O" holds
from then on); for the same mesh and checkpoint its decisions are deterministic.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

import numpy as np
from drapecell.api import (
    HUMAN,
    AreaFeature,
    Check,
    Decision,
    EdgeFeature,
    Features,
    Material,
    PluginError,
    Selection,
    face_of,
    hookimpl,
    is_multi_face,
    predicted_max_shear_rad,
)

# The kinds the learned scorer knows (the demonstrations' hand tools), in its score order.
SCORED_KINDS = ("squeegee", "roller", "stamp")
# Checks of the rule selector that state its feature-kind preference rather than a tool's limit.
KIND_RULES = frozenset({"edge is outside", "edge is inside", "area is flat or single-curved"})


def _mm(m: float) -> str:
    return f"{m * 1000:.1f} mm"


class RulesPredictorSelector:
    name = "rules+predictor"
    needs_mesh = True  # regions are cut from the mould's surface

    def __init__(self, scorer: Any = None, rules: Any = None, spacing_m: float = 0.05) -> None:
        self._scorer = scorer
        self._rules = rules
        self.spacing_m = spacing_m

    @property
    def rules(self) -> Any:
        """The rule selector whose checks are the constraints: the one given, else the ``rules`` a plugin offers."""
        if self._rules is None:
            from drapecell.api import load_plugins

            offered = load_plugins().offered("tool_selector")
            if "rules" not in offered:
                raise PluginError(self.name, "no 'rules' tool selector is installed; its checks are this selector's constraints")
            self._rules = offered["rules"]
        return self._rules

    def scorer(self) -> Any:
        """The learned tool scorer: the one given, else the first a plugin offers."""
        if self._scorer is None:
            from drapecell.api import load_plugins

            offered = load_plugins().offered("tool_scorer")
            if not offered:
                raise PluginError(
                    self.name,
                    "no tool scorer is installed (drapecell_register_tool_scorers); the built-in "
                    "one ships with drapecell.plugins.predictors (drapecell tools ship)",
                )
            self._scorer = next(iter(offered.values()))
        return self._scorer

    # --- constraints ---------------------------------------------------------------------------
    def constraints(self, feature: EdgeFeature | AreaFeature, tool: Any, kind: str, material: Material) -> list[Check]:
        """The checks that say whether ``tool`` (of ``kind``) can work ``feature`` at all: the rule
        selector's checks for it, less its feature-kind preferences (``KIND_RULES``)."""
        r = self.rules
        if isinstance(feature, EdgeFeature):
            if kind == "squeegee":
                checks = r._squeegee_checks(tool, feature)
            elif kind == "roller":
                checks = r._roller_checks(tool, feature)
            else:
                checks = [Check("a stamp works areas", False, "a flat stamp can neither press into nor round an edge")]
            return [c for c in checks if c.rule not in KIND_RULES]
        checks: list[Check] = []
        if feature.family == "double_curved":
            allowed = r.params.shear_margin * material.locking_angle_rad
            checks.append(r._shear_check(feature, material, predicted_max_shear_rad(feature), allowed))
        if kind == "stamp":
            checks += [c for c in r._stamp_checks(tool, feature) if c.rule not in KIND_RULES]
        else:  # blade or roller sweep a strip as wide as themselves (the rules' narrow-strip check)
            width = tool.blade_width_m if kind == "squeegee" else tool.width_m
            checks.append(
                Check(
                    f"{kind} fits the area",
                    width <= max(feature.inscribed_width_m, 1e-9) * 2.0,
                    f"area {_mm(feature.inscribed_width_m)} wide inside vs {kind} {_mm(width)}",
                )
            )
        return checks

    def feasible(self, feature, tools: dict, material: Material) -> dict[str, tuple[Any, list[Check]]]:
        """Scored kind → (tool, checks) for every kind a tool is offered for; feasible when all pass."""
        out = {}
        for kind in SCORED_KINDS:
            tool = next((t for t in tools.values() if t.kind == kind), None)
            if tool is None:
                out[kind] = (None, [Check(f"a {kind} is available", False, f"no {kind} offered")])
            else:
                out[kind] = (tool, self.constraints(feature, tool, kind, material))
        return out

    def _allowed(self, feature, tools: dict, material: Material) -> list[str]:
        return [k for k, (_, checks) in self.feasible(feature, tools, material).items() if all(c.passed for c in checks)]

    # --- choices -------------------------------------------------------------------------------
    def region_choices(
        self, features: Features, regions: list, scores: np.ndarray, tools: dict, material: Material = Material()
    ) -> list[str]:
        """The tool kind for each region: the best-scoring kind its feature's constraints allow;
        the rules' suction grid where they chose it; ``human`` where nothing is allowed."""
        by_id = {f.id: f for f in features.all()}
        rule_kind = {d.feature_id: d.tool_kind for d in self.rules.select(features, tools, material).decisions}
        allowed = {fid: self._allowed(f, tools, material) for fid, f in by_id.items()}
        out = []
        for r, s in zip(regions, scores):
            if rule_kind[r.feature_id] not in SCORED_KINDS and rule_kind[r.feature_id] != HUMAN:
                out.append(rule_kind[r.feature_id])
                continue
            ok = allowed[r.feature_id]
            out.append(max(ok, key=lambda k: s[SCORED_KINDS.index(k)]) if ok else HUMAN)
        return out

    def select(
        self,
        features: Features,
        tools: dict,
        material: Material = Material(),
        mesh: Any = None,
        regions: list | None = None,
        region_scores: np.ndarray | None = None,
    ) -> Selection:
        """One decision per feature. ``mesh`` (the mould, as ``features`` were extracted from it) is
        needed unless ``regions`` (and optionally their ``region_scores``) are given."""
        if regions is None:
            if mesh is None:
                raise ValueError(
                    "the rules+predictor selector scores regions of the mould's surface: call select(features, tools, material, mesh=mesh)"
                )
            from drapecell.api import regions_of

            regions = regions_of(mesh, features, features.mesh_name, self.spacing_m)
        scores = self.scorer().score_regions(regions) if region_scores is None else region_scores
        rule_sel = self.rules.select(features, tools, material)
        choices = self.region_choices(features, regions, scores, tools, material)
        decisions, notes, disagree = [], [], []
        for feat in features.all():
            idx = [i for i, r in enumerate(regions) if r.feature_id == feat.id]
            d_rules = rule_sel.for_feature(feat.id)
            decisions.append(self._decide(feat, d_rules, scores[idx] if idx else None, [choices[i] for i in idx], tools, material))
            op = decisions[-1].opinions
            if not op["agree"]:
                disagree.append(
                    f"{feat.id} ({feat.kind}): rules {op['rules']}, predictor {op['predictor']}"
                    + (f" ({op['scores'][op['predictor']]:.0%})" if op["predictor"] in op["scores"] else "")
                )
        if disagree:
            notes.append("rules and predictor disagree on " + "; ".join(disagree))
        changed = [
            f"{d.feature_id} → {d.tool_kind} (rules: {d.opinions['rules']})" for d in decisions if d.tool_kind != d.opinions["rules"]
        ]
        if changed:
            notes.append("chosen differently from the rules: " + "; ".join(changed))
        human = [d.feature_id for d in decisions if d.tool == HUMAN]
        if human:
            notes.append(f"for the human: {', '.join(human)}")
        return Selection(self.name, decisions, notes)

    def _decide(
        self, feat, d_rules: Decision, scores: np.ndarray | None, region_choices: list[str], tools: dict, material: Material
    ) -> Decision:
        feasible = self.feasible(feat, tools, material)
        mean = {k: float(v) for k, v in zip(SCORED_KINDS, scores.mean(axis=0))} if scores is not None and len(scores) else {}
        predictor = max(mean, key=mean.get) if mean else "none"
        opinions: dict[str, Any] = {
            "rules": d_rules.tool_kind,
            "predictor": predictor,
            "agree": d_rules.tool_kind == predictor,
            "scores": {k: round(v, 4) for k, v in mean.items()},
            "regions": len(region_choices),
            "region_choices": dict(Counter(region_choices)),
            "allowed": [k for k, (_, c) in feasible.items() if all(x.passed for x in c)],
        }
        all_checks = [Check(f"{k}: {c.rule}", c.passed, c.detail) for k, (_, cs) in feasible.items() for c in cs]
        if d_rules.tool_kind not in SCORED_KINDS and d_rules.tool_kind != HUMAN:  # the suction grid
            return Decision(
                feat.id,
                feat.kind,
                d_rules.tool,
                d_rules.tool_kind,
                f"rules: {d_rules.reason}; the predictor knows only hand tools (it scores {predictor} best)",
                d_rules.checks,
                d_rules.alternative,
                opinions,
            )
        allowed = opinions["allowed"]
        if not allowed or not mean:
            why = "no tool the rules allow" if not allowed else "no region to score"
            return Decision(
                feat.id,
                feat.kind,
                HUMAN,
                HUMAN,
                f"{why}: " + "; ".join(dict.fromkeys(c.detail for c in all_checks if not c.passed)),
                all_checks,
                None,
                opinions,
            )
        kind = max(allowed, key=mean.get)
        tool, checks = feasible[kind]
        ranked = ", ".join(f"{k} {mean[k]:.0%}" for k in sorted(mean, key=mean.get, reverse=True))
        ruled_out = [k for k in SCORED_KINDS if k not in allowed]
        reason = (
            f"{kind}: predictor scores {ranked}"
            + (f"; rules rule out {', '.join(ruled_out)}" if ruled_out else "")
            + f"; rules would take {d_rules.tool_kind}"
            + ("" if opinions["agree"] else " (disagree)")
            + "; "
            + "; ".join(c.detail for c in checks)
        )
        if len(opinions["region_choices"]) > 1:  # a laminator would switch tools within this feature
            reason += "; by region: " + ", ".join(f"{k} {n}" for k, n in sorted(opinions["region_choices"].items()))
        return Decision(feat.id, feat.kind, tool.name, kind, reason, checks, self._combined_face(feat, kind, tools, material), opinions)

    def _combined_face(self, feat, kind: str, tools: dict, material: Material) -> str | None:
        for c in tools.values():
            if not is_multi_face(c):
                continue
            face = face_of(c, kind)
            if face is not None and all(x.passed for x in self.constraints(feat, face, kind, material)):
                return face.name
        return None


@hookimpl
def drapecell_register_tool_selectors() -> list:
    return [RulesPredictorSelector()]
