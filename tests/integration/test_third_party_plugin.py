"""The example third-party package, really installed (into a folder on PYTHONPATH), is listed by
`drapecell plugins` and runs from a recipe."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import ROOT

pytestmark = pytest.mark.integration

PACKAGE = ROOT / "examples" / "plugins" / "drapecell-joint-sweep"


def test_third_party_skill_installs_lists_and_runs(tmp_path):
    target = tmp_path / "site"
    install = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation", "--target", str(target), str(PACKAGE)],
        capture_output=True,
        text=True,
    )
    assert install.returncode == 0, install.stderr
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")])}
    listed = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "plugins"], capture_output=True, text=True, env={**env, "COLUMNS": "200"}
    )
    assert listed.returncode == 0, listed.stderr
    row = next(line for line in listed.stdout.splitlines() if "joint_sweep" in line)
    assert "drapecell-joint-sweep" in row and "0.1.0" in row and "loaded" in row
    ran = subprocess.run(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(PACKAGE / "recipe.yaml"), "--runs-dir", str(tmp_path / "runs")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert ran.returncode == 0, ran.stdout + ran.stderr
    assert "run succeeded" in ran.stdout and "wrist_3_joint ±60°" in ran.stdout.replace("\n", " ")
