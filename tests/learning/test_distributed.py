"""Data-parallel training: two gloo processes started by torchrun make the same model as one process."""

from __future__ import annotations

import os
import socket
import subprocess
import sys

import pytest
import torch
from drapecell.core.cli import app
from drapecell.core.learning.dataset import BuildConfig, build_dataset
from typer.testing import CliRunner

TRAIN = ["--extractor", "edgeconv", "--no-mould", "--steps", "3", "--batch", "4", "--unroll", "1", "--beta", "0", "--seed", "2"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    path = tmp_path_factory.mktemp("ddp") / "tiny.h5"
    build_dataset(
        path,
        BuildConfig(
            train_moulds=("tray",),
            test_mould="dome",
            recordings_per_mould=1,
            heldout_recordings=1,
            frames=12,
            points=96,
            resolution_scale=0.4,
            seed=3,
        ),
    )
    return path


@pytest.mark.slow
def test_two_gloo_processes_train_the_same_model_as_one(tiny, tmp_path):
    one = tmp_path / "one.pt"
    r = CliRunner().invoke(app, ["train", str(tiny), "--out", str(one), *TRAIN])
    assert r.exit_code == 0, r.output
    two = tmp_path / "two.pt"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc-per-node", "2", "--master-addr", "127.0.0.1"]
    cmd += ["--master-port", str(_free_port()), "-m", "drapecell.core.cli", "train", str(tiny), "--out", str(two), *TRAIN]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-4000:]
    a = torch.load(one, weights_only=True)
    b = torch.load(two, weights_only=True)
    assert b["processes"] == 2 and a["processes"] == 1
    init = None
    for key, value in a["state_dict"].items():
        assert torch.allclose(value, b["state_dict"][key], atol=1e-6, rtol=1e-5), key
        if key == "last.weight":
            init = value
    assert init is not None and init.abs().max() > 0  # three steps moved the zero-initialised head: the test compares trained models
    assert a["val_epe"][-1][1] == pytest.approx(b["val_epe"][-1][1], rel=1e-5)


def test_batch_that_does_not_divide_among_the_processes_is_refused(tmp_path, monkeypatch):
    from drapecell.core.learning.train import TrainConfig, train

    monkeypatch.setenv("WORLD_SIZE", "3")
    with pytest.raises(ValueError, match="does not divide among 3"):  # before any data is read
        train(tmp_path / "absent.h5", tmp_path / "x.pt", TrainConfig(batch=4))


def test_cuda_without_a_gpu_is_one_clear_line(tmp_path):
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    r = CliRunner().invoke(app, ["train", str(tmp_path / "absent.h5"), "--out", str(tmp_path / "c.pt"), "--device", "cuda", "--steps", "1"])
    assert r.exit_code == 2 and "no CUDA device" in r.output and not (tmp_path / "c.pt").exists()
