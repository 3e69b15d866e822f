"""The shipped checkpoint: registered through the plugin hook, matches its card, and re-evaluated
on freshly rendered demonstrations of the held-out mould it never saw."""

from __future__ import annotations

from importlib import metadata as md

import pytest
import torch
from drapecell.core.learning.dataset import BuildConfig, build_dataset
from drapecell.core.learning.evaluate import EvalConfig, evaluate
from drapecell.core.learning.predictors import sha256
from drapecell.core.plugins import load_plugins
from drapecell.plugins import predictors


@pytest.fixture(scope="module")
def entry():
    entries = predictors.drapecell_register_predictors()
    assert entries, "no checkpoint shipped in plugins/predictors/checkpoints"
    return entries[0]


def test_the_plugin_host_offers_the_shipped_predictor(entry):
    ep = md.EntryPoint(name="predictors_builtin", value="drapecell.plugins.predictors", group="drapecell")
    host = load_plugins(autoload=True, entry_points=[ep])
    assert not host.failures() and entry.name in host.offered("predictor")


def test_the_card_matches_the_checkpoint(entry):
    card = entry.card()
    assert card["sha256"] == sha256(entry.checkpoint) and card["bytes"] < 5_000_000
    assert any("drapecell train" in c for c in card["commands"]) and any("dataset build" in c for c in card["commands"])
    assert card["dataset"]["test_mould"] == "dome" and "dome" not in card["dataset"]["config"]["train_moulds"]
    model = entry.load()
    assert model.cfg.name == card["model"]["extractor"] + ("-M" if card["model"]["mould"] else "")


def test_reevaluated_on_fresh_heldout_demonstrations(entry, tmp_path):
    """Two new dome recordings (a seed the training data did not use): the model's tool end-point
    error must stay below the identity's at 1 and 5 frames, as it was in the card's evaluation."""
    card = entry.card()
    data = card["dataset"]["config"]
    path = tmp_path / "fresh.h5"
    build_dataset(path, BuildConfig(train_moulds=(), test_mould="dome", heldout_recordings=2, frames=20,
                                    points=data["points"], resolution_scale=data["resolution_scale"],
                                    voxel_m=data["voxel_m"], seed=data["seed"] + 101))
    torch.set_num_threads(1)
    res = evaluate(path, {"shipped": entry.load()}, EvalConfig(horizons=(1, 5), stride=3))
    for h in (1, 5):
        assert res.epe_mm["shipped"][h] < res.epe_mm["identity"][h], res.epe_mm
    card_epe = card["heldout_evaluation"]["epe_mm"]
    assert card_epe["shipped"]["1"] < card_epe["identity"]["1"]
