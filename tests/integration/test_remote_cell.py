"""`drapecell run --zenoh CONFIG` connects to drivers that were started elsewhere (here: separate
processes with their own config files) and starts the safety monitor beside itself."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT, start_process, stop_process
from drapecell.core.bus import free_port

pytestmark = pytest.mark.integration

DEMO = ROOT / "examples" / "recipes" / "demo_move.yaml"


def configs(tmp_path, port: int):
    common = "scouting: { multicast: { enabled: false } }, transport: { link: { tx: { lease: 1000 } } },"
    runtime = tmp_path / "runtime.json5"
    runtime.write_text(f'{{ mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, {common} }}')
    driver = tmp_path / "driver.json5"
    driver.write_text(
        f'{{ mode: "peer", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, listen: {{ endpoints: ["tcp/127.0.0.1:0"] }}, {common} }}'
    )
    return runtime, driver


def run(tmp_path, runtime_config, *extra: str):
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "drapecell.core.cli",
            "run",
            str(DEMO),
            "--zenoh",
            str(runtime_config),
            "--runs-dir",
            str(tmp_path / "runs"),
            *extra,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.slow
def test_run_against_separately_started_drivers(tmp_path):
    runtime, driver = configs(tmp_path, free_port())
    arm = start_process(
        [
            "driver",
            "cobot",
            "--backend",
            "sim",
            "--name",
            "arm",
            "--cell",
            "sim",
            "--zenoh",
            str(driver),
            "--initial-joints-deg",
            "0,-90,90,-90,-90,0",
        ],
        tmp_path / "arm.log",
    )
    try:
        result = run(tmp_path, runtime)
        assert result.returncode == 0, result.stdout + result.stderr
        assert "run succeeded" in result.stdout
        assert arm.poll() is None, "the runtime does not own drivers it did not start"
        run_dir = next((tmp_path / "runs").iterdir())
        assert "safety monitor on cell 'sim'" in (run_dir / "processes" / "safety-monitor.log").read_text()
    finally:
        stop_process(arm)


def test_a_runtime_config_without_a_listen_endpoint_is_refused_clearly(tmp_path):
    runtime, _ = configs(tmp_path, free_port())
    runtime.write_text(runtime.read_text().replace('listen: { endpoints: ["tcp/127.0.0.1:', 'connect: { endpoints: ["tcp/127.0.0.1:'))
    result = run(tmp_path, runtime, "--connect-timeout", "2")
    assert result.returncode == 2, result.stdout + result.stderr
    assert "must listen on a fixed endpoint" in result.stderr and "Traceback" not in result.stderr
