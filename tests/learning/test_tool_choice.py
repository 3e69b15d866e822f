"""Tool choice from the learned predictor: the expert's preferences, the scores, the rules+predictor
selector (rules as constraints, disagreements reported), the accuracy measure, and the shipped
classifier re-checked on freshly built regions of the held-out mould."""

from __future__ import annotations

import math
from importlib import metadata as md

import numpy as np
import pytest
import torch
from drapecell.core.geometry.features import extract_features
from drapecell.core.learning.demos import load_mould
from drapecell.core.learning.predictors import sha256
from drapecell.core.learning.regions import Region, mould_regions, regions_of
from drapecell.core.learning.tool_choice import TOOL_KINDS, accuracy, evaluate_tool_choice
from drapecell.core.learning.tool_expert import LaminatorPrefs, expert_tool
from drapecell.core.materials import Material
from drapecell.core.plugins import load_plugins
from drapecell.core.selection import HUMAN, Decision
from drapecell.plugins import predictors
from drapecell.plugins.selector_learned import KIND_RULES, SCORED_KINDS, RulesPredictorSelector
from drapecell.plugins.selector_rules import RuleSelector
from drapecell.plugins.tools import drapecell_register_tools

torch.set_num_threads(1)
TOOLS = {t.name: t for t in drapecell_register_tools()}


class FixedScorer:
    """A stand-in scorer that gives every region the same scores (to drive the selector)."""

    def __init__(self, **scores: float) -> None:
        total = sum(scores.values())
        self.row = np.array([scores.get(k, 0.0) / total for k in TOOL_KINDS])

    def score_regions(self, regions: list) -> np.ndarray:
        return np.tile(self.row, (len(regions), 1))


@pytest.fixture(scope="module")
def omega():
    mesh = load_mould("omega_stringer")
    features = extract_features(mesh)
    return mesh, features, regions_of(mesh, features, "omega_stringer", 0.08, seed=0)


@pytest.fixture(scope="module")
def entry():
    entries = predictors.tool_scorer_entries()
    assert entries, "no tool classifier shipped in plugins/predictors/tool_checkpoints"
    return entries[0]


def _region(kind: str, slope_deg: float = 0.0, border_m: float = 1.0, fillet_m: float = math.nan) -> Region:
    z = np.array([0.0, 0.0, 1.0])
    return Region(
        "f/0",
        "hand",
        "f",
        kind,
        np.zeros(3),
        z,
        np.array([1.0, 0.0, 0.0]),
        math.radians(slope_deg),
        border_m,
        fillet_m,
        np.zeros((4, 6), np.float32),
    )


# --- the truth -------------------------------------------------------------------------------------


def test_the_expert_chooses_by_local_geometry_not_by_feature_kind_alone():
    prefs = LaminatorPrefs()
    assert expert_tool(_region("outside"))[0] == "squeegee"
    assert expert_tool(_region("inside", fillet_m=0.015))[0] == "roller"
    assert expert_tool(_region("inside", fillet_m=0.004))[0] == "squeegee"  # tighter than the roller
    assert expert_tool(_region("flat", slope_deg=10, border_m=0.2))[0] == "stamp"
    assert expert_tool(_region("flat", slope_deg=10, border_m=prefs.stamp_runout_m - 0.01))[0] == "squeegee"
    assert expert_tool(_region("single_curved", slope_deg=60, border_m=0.2))[0] == "roller"
    # one feature kind, several tools: the dome's flat plate gets the stamp and the blade
    _, _, regions = mould_regions("dome", 0.08)
    plate = {expert_tool(r)[0] for r in regions if r.feature_kind == "flat"}
    assert plate == {"stamp", "squeegee"}


def test_accuracy_on_a_hand_made_case():
    truth = ["roller", "stamp", "squeegee", "stamp"]
    assert accuracy(truth, ["roller", HUMAN, "squeegee", "roller"]) == 0.5
    assert accuracy(truth, truth) == 1.0
    assert accuracy(truth, ["suction_grid"] * 4) == 0.0
    with pytest.raises(ValueError):
        accuracy(truth, truth[:3])


# --- the combined selector -------------------------------------------------------------------------


def test_the_kind_rules_it_sets_aside_are_the_rule_selectors_own():
    """KIND_RULES names checks of the rule selector; a renamed rule must not silently become a constraint."""
    rules, mesh = RuleSelector(), load_mould("omega_stringer")
    features = extract_features(mesh)
    names = {c.rule for d in rules.select(features, TOOLS, Material()).decisions for c in d.checks}
    assert KIND_RULES <= names


@pytest.mark.parametrize("favourite", SCORED_KINDS)
def test_never_picks_a_tool_the_rules_forbid(omega, favourite):
    mesh, features, regions = omega
    sel = RulesPredictorSelector(FixedScorer(**{favourite: 0.9, **{k: 0.05 for k in SCORED_KINDS if k != favourite}}))
    selection = sel.select(features, TOOLS, Material(), regions=regions)
    by_id = {f.id: f for f in features.all()}
    for d in selection.decisions:
        feasible = sel.feasible(by_id[d.feature_id], TOOLS, Material())
        if d.tool_kind in feasible:
            assert all(c.passed for c in feasible[d.tool_kind][1]), d
        else:
            assert d.tool_kind == HUMAN or d.tool_kind == d.opinions["rules"]
    # the stamp on an edge, the roller on the omega's 2.5 mm outside edges: ruled out whatever the scores
    for f in features.edges:
        d = selection.for_feature(f.id)
        assert d.tool_kind != "stamp"
        if f.kind == "outside":
            assert d.tool_kind == "squeegee"
    choices = sel.region_choices(features, regions, FixedScorer(stamp=1.0).score_regions(regions), TOOLS)
    assert all(c != "stamp" for c, r in zip(choices, regions) if r.is_edge)


def test_disagreements_are_marked_and_listed(omega):
    _, features, regions = omega
    selection = RulesPredictorSelector(FixedScorer(stamp=0.8, squeegee=0.1, roller=0.1)).select(
        features, TOOLS, Material(), regions=regions
    )
    rules = RuleSelector().select(features, TOOLS, Material())
    for d in selection.decisions:
        assert d.opinions["rules"] == rules.for_feature(d.feature_id).tool_kind
        assert d.opinions["predictor"] == "stamp"
        assert d.opinions["agree"] == (d.opinions["rules"] == "stamp")
        assert "opinions" in d.as_dict()
    disagree = [d.feature_id for d in selection.decisions if not d.opinions["agree"]]
    assert disagree and all(fid in selection.notes[0] for fid in disagree)
    assert selection.notes[0].startswith("rules and predictor disagree on")
    # a decision without opinions serialises as before
    assert "opinions" not in Decision("f", "flat", "stamp", "stamp", "r").as_dict()


def test_needs_the_mould_surface(omega):
    _, features, _ = omega
    with pytest.raises(ValueError, match="mesh"):
        RulesPredictorSelector(FixedScorer(stamp=1.0)).select(features, TOOLS, Material())


# --- the shipped scorer ------------------------------------------------------------------------------


def test_the_plugin_host_offers_the_scorer_and_the_selector(entry):
    eps = [
        md.EntryPoint(name="predictors_builtin", value="drapecell.plugins.predictors", group="drapecell"),
        md.EntryPoint(name="selector_learned", value="drapecell.plugins.selector_learned", group="drapecell"),
    ]
    host = load_plugins(autoload=True, entry_points=eps)
    assert not host.failures()
    assert entry.name in host.offered("tool_scorer") and "rules+predictor" in host.offered("tool_selector")


def test_scores_sum_to_one(entry, omega):
    _, _, regions = omega
    s = entry.score_regions(regions)
    assert s.shape == (len(regions), len(TOOL_KINDS)) and np.all(s >= 0)
    np.testing.assert_allclose(s.sum(axis=1), 1.0, atol=1e-6)
    one = entry.tool_scores(regions[0])
    assert set(one) == set(TOOL_KINDS) and math.isclose(sum(one.values()), 1.0, abs_tol=1e-6)


def test_the_card_matches_and_its_heldout_accuracy_reproduces(entry):
    """Regions of the dome built afresh from its mesh with the card's settings give the card's
    accuracies; a fresh surface sampling (another seed) stays within a few points of them and the
    predictor stays well above the rules, as recorded."""
    card = entry.card()
    assert card["sha256"] == sha256(entry.checkpoint) and card["bytes"] < 1_000_000
    assert card["data"]["test_mould"] == "dome" and "dome" not in card["data"]["train_moulds"]
    assert any("drapecell tools train" in c for c in card["commands"])
    rec = card["heldout_evaluation"]
    host = load_plugins()
    rules = host.offered("tool_selector")["rules"]
    ev = evaluate_tool_choice("dome", rules, RulesPredictorSelector(entry), TOOLS, Material(), entry, rec["spacing_m"], rec["seed"])
    assert ev.regions == rec["regions"]
    for method, acc in rec["accuracy"].items():
        assert ev.accuracy[method] == pytest.approx(acc, abs=0.005), method
    fresh = evaluate_tool_choice("dome", rules, RulesPredictorSelector(entry), TOOLS, Material(), entry, rec["spacing_m"], rec["seed"] + 7)
    assert fresh.accuracy["predictor"] == pytest.approx(rec["accuracy"]["predictor"], abs=0.1)
    assert fresh.accuracy["predictor"] > fresh.accuracy["rules"] + 0.2


def test_propose_motion_rolls_out_from_the_tool_at_the_region(entry):
    _, _, regions = mould_regions("dome", 0.1)
    region = next(r for r in regions if r.feature_kind == "flat")
    m = entry.propose_motion(region, "stamp", horizon=3)
    assert m.path.shape == (4, 3) and np.isfinite(m.path).all() and m.tool_points > 0
    assert np.linalg.norm(m.start_tcp - region.centre) < 0.01  # the last observed frame touches down
    assert np.linalg.norm(m.tcp_path[0] - m.start_tcp) < 1e-9
    assert m.step_m.max() < 0.05  # a frame's motion, not a jump
