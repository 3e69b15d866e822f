"""The shipped checkpoint: registered through the plugin hook, matches its card, beats the baselines
in the figures its card records, and re-evaluates to those figures on the held-out recordings
rebuilt from the card's dataset config."""

from __future__ import annotations

import hashlib
from importlib import metadata as md

import h5py
import pytest
import torch
from drapecell.core.learning.dataset import BuildConfig, build_dataset
from drapecell.core.learning.evaluate import EvalConfig, evaluate
from drapecell.core.learning.predictors import sha256
from drapecell.core.plugins import load_plugins
from drapecell.plugins import predictors

BASELINES = ("identity", "constant velocity")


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
    assert any(c.startswith("drapecell train") for c in card["commands"])
    assert any(c.startswith("drapecell dataset build") for c in card["commands"])
    assert card["dataset"]["test_mould"] == "dome" and "dome" not in card["dataset"]["config"]["train_moulds"]
    model = entry.load()
    assert model.cfg.name == card["model"]["extractor"] + ("-M" if card["model"]["mould"] else "")
    train_cmd = next(c for c in card["commands"] if c.startswith("drapecell train"))
    assert f"--seed {card['train']['seed']}" in train_cmd and f"--steps {card['train']['steps']}" in train_cmd


def test_the_recorded_heldout_figures_beat_both_baselines(entry):
    """Issue #7's bar, on the figures the card records (the whole held-out split): under the identity
    and constant velocity in CD and EMD at 5 and 10 frames, in tool end-point error at every horizon."""
    ev = entry.card()["heldout_evaluation"]
    for metric, horizons in (("cd_mm2", ("5", "10")), ("emd_mm2", ("5", "10")), ("epe_mm", ("1", "5", "10"))):
        for h in horizons:
            for base in BASELINES:
                assert ev[metric]["shipped"][h] < ev[metric][base][h], (metric, h, base, ev[metric])


def test_reevaluated_on_rebuilt_heldout_recordings(entry, tmp_path):
    """Rebuild only the held-out mould's first recordings from the card's build config: each recording
    is seeded by itself, so they must be the same bytes as in the training-time dataset; the model
    must then score what the card recorded for them (1 thread, so float sums match closely)."""
    card = entry.card()
    sub = card["heldout_evaluation"]["reproduce"]
    data = card["dataset"]["config"]
    path = tmp_path / "rebuilt.h5"
    build_dataset(
        path,
        BuildConfig(
            train_moulds=(),
            test_mould=data["test_mould"],
            heldout_recordings=len(sub["recordings"]),
            frames=data["frames"],
            points=data["points"],
            resolution_scale=data["resolution_scale"],
            voxel_m=data["voxel_m"],
            seed=data["seed"],
            people=data.get("people", 0),  # a config from before people: each style drawn on its own
        ),
    )
    with h5py.File(path, "r") as f:
        rebuilt = {k: hashlib.sha256(f["recordings"][k]["points"][()].tobytes()).hexdigest() for k in sub["recordings"]}
    assert rebuilt == sub["points_sha256"]
    torch.set_num_threads(1)
    ec = sub["eval_config"]
    res = evaluate(
        path, {"shipped": entry.load()}, EvalConfig(horizons=tuple(ec["horizons"]), stride=ec["stride"], recordings=tuple(ec["recordings"]))
    )
    assert res.windows == sub["windows"]
    for metric in ("cd_mm2", "emd_mm2", "epe_mm"):
        got, recorded = getattr(res, metric), sub[metric]
        for method in ("shipped", *BASELINES):
            for h, value in recorded[method].items():
                assert got[method][int(h)] == pytest.approx(value, rel=1e-4, abs=1e-6), (metric, method, h)
    for h in (1, 5, 10):  # and on these recordings too, the model's tool points are nearer the truth
        assert res.epe_mm["shipped"][h] < res.epe_mm["identity"][h], res.epe_mm
