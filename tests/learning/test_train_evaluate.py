"""Training and evaluation end to end on a tiny dataset, through the CLI."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from drapecell.core.cli import app
from drapecell.core.learning.dataset import BuildConfig, build_dataset, load_recordings
from drapecell.core.learning.evaluate import (
    EvalConfig,
    constant_velocity,
    evaluate,
    markdown,
)
from drapecell.core.learning.models import ModelConfig, build_model
from drapecell.core.learning.train import (
    TrainConfig,
    learning_rate,
    load_config,
    load_model,
    train,
    train_command,
)
from drapecell.core.learning.windows import cut
from typer.testing import CliRunner

SMALL = ModelConfig("edgeconv", width=16, k=8, k_flow=8)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds") / "tiny.h5"
    cfg = BuildConfig(
        train_moulds=("tray",),
        test_mould="dome",
        recordings_per_mould=1,
        heldout_recordings=1,
        frames=15,
        points=128,
        resolution_scale=0.4,
        seed=3,
    )
    build_dataset(path, cfg)
    return path


def test_windows_carry_the_true_tool_motion(tiny):
    rec = load_recordings(tiny, ("heldout",))[0]
    w = cut(rec, 3, 10)
    assert w.frames.shape == (4, 128, 6) and w.future.shape == (10, 128, 6) and w.tool_future.shape == (10, 128, 3)
    assert np.array_equal(w.tool_future[:, ~w.tool], np.repeat(rec.points[3:4, ~w.tool, :3], 10, 0))
    # The flange moves each frame, so the tool points do too.
    assert w.tool.any() and np.linalg.norm(w.tool_future[-1, w.tool] - rec.points[3, w.tool, :3], axis=-1).min() > 0
    with pytest.raises(ValueError, match="does not fit"):
        cut(rec, 5, 10)


def test_constant_velocity_of_a_rigid_shift_is_that_shift_per_frame():
    frames = torch.zeros(1, 4, 10, 6)
    frames[0, :, :, :3] = torch.rand(10, 3) * 0.1
    frames[0, 3, :, :3] = frames[0, 2, :, :3] + torch.tensor([0.002, 0.0, 0.0])  # 2 mm: well under the spacing
    out = constant_velocity(frames, 5)
    assert torch.allclose(out[4] - frames[0, 3, :, :3], torch.tensor([0.010, 0.0, 0.0]).expand(10, 3), atol=1e-6)


def test_an_untrained_model_scores_exactly_as_the_identity_and_the_oracle_has_no_tool_error(tiny):
    res = evaluate(tiny, {"untrained": build_model(SMALL).eval()}, EvalConfig(stride=10))
    assert res.windows >= 1
    for table in (res.cd_mm2, res.emd_mm2, res.epe_mm):
        assert table["untrained"] == table["identity"]
    assert all(v == 0.0 for v in res.epe_mm["oracle (floor)"].values())
    assert res.epe_mm["identity"][10] > res.epe_mm["identity"][1] > 0
    assert "| identity |" in markdown(res)


def test_training_writes_a_checkpoint_that_reloads_to_the_same_model(tiny, tmp_path):
    out = tmp_path / "m.pt"
    report = train(tiny, out, TrainConfig(SMALL, steps=3, batch=2, val_every=3, val_windows=4, correspondence=1.0, unroll=2))
    assert len(report.train_loss) == 3 and [s for s, _ in report.val_chamfer] == [0, 3]
    assert [s for s, _ in report.val_epe] == [0, 3] and report.val_epe[0][1] > 0  # the identity misses the tool
    model = load_model(out)
    frames = torch.from_numpy(cut(load_recordings(tiny, ("train",))[0], 5, 1).frames[None])
    torch.manual_seed(0)
    ref = build_model(SMALL)
    ref.load_state_dict(torch.load(out, weights_only=True)["state_dict"])
    assert torch.equal(model(frames), ref.eval()(frames))
    assert model(frames).abs().max() > 0  # three steps moved it off the identity


def test_cli_trains_and_evaluates(tiny, tmp_path):
    runner = CliRunner()
    ckpt = tmp_path / "cli.pt"
    r = runner.invoke(app, ["train", str(tiny), "--out", str(ckpt), "--steps", "2", "--batch", "1"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["evaluate", str(ckpt), "--dataset", str(tiny), "--out", str(tmp_path / "ev"), "--stride", "10"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "ev" / "results.png").stat().st_size > 1000
    assert "constant velocity" in (tmp_path / "ev" / "results.md").read_text()


def test_cosine_schedule_warms_up_then_decays_to_zero():
    cfg = TrainConfig(steps=100, lr=1e-3, lr_schedule="cosine", warmup_steps=10)
    assert learning_rate(cfg, 5) == pytest.approx(5e-4) and learning_rate(cfg, 10) == pytest.approx(1e-3)
    assert learning_rate(cfg, 55) == pytest.approx(5e-4) and learning_rate(cfg, 100) == pytest.approx(0.0, abs=1e-12)
    assert learning_rate(TrainConfig(lr=2e-3, lr_schedule="constant"), 77) == 2e-3
    with pytest.raises(ValueError, match="lr_schedule"):
        learning_rate(TrainConfig(lr_schedule="step"), 1)


def test_the_recorded_train_command_reproduces_the_config(tiny, tmp_path):
    """A card's train command, run through the CLI, trains with exactly the config it was written from."""
    cfg = TrainConfig(
        ModelConfig("edgeconv", True),
        steps=2,
        batch=1,
        lr=5e-4,
        lr_schedule="cosine",
        warmup_steps=1,
        beta=0.0,
        correspondence=50.0,
        unroll=2,
        seed=3,
    )
    out = tmp_path / "cmd.pt"
    cmd = train_command(cfg, tiny, out)
    assert cmd.startswith("drapecell train ")
    r = CliRunner().invoke(app, cmd.split()[1:])
    assert r.exit_code == 0, r.output
    assert load_config(out) == cfg


def test_an_untrained_rigid_flow_model_scores_as_the_rigid_baseline_and_trains(tiny, tmp_path):
    from drapecell.core.learning.evaluate import RIGID

    cfg = ModelConfig("edgeconv", True, width=16, k=8, arch="rigid-flow")
    res = evaluate(tiny, {"untrained": build_model(cfg).eval()}, EvalConfig(stride=10))
    for table in (res.cd_mm2, res.emd_mm2, res.epe_mm):
        for h, value in table[RIGID].items():
            assert table["untrained"][h] == pytest.approx(value, rel=1e-5, abs=1e-6)
    tc = TrainConfig(ModelConfig("edgeconv", True, arch="rigid-flow"), steps=2, batch=2, unroll=4, beta=0.0, warmup_steps=1, seed=1)
    out = tmp_path / "rf.pt"
    cmd = train_command(tc, tiny, out)
    assert "--arch rigid-flow" in cmd
    r = CliRunner().invoke(app, cmd.split()[1:])
    assert r.exit_code == 0, r.output
    assert load_config(out) == tc and load_model(out).cfg.name == "rigid-flow-M"
