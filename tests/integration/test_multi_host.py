"""A multi-host cell: the arm's driver on its own host (a network namespace this test creates,
joined to the router's host by a veth link). Cutting that link stops the arm (its heartbeat
stops arriving) and ends the run (its liveliness lease expires); both are seen once the link is
back. Needs root for `ip netns`; the addresses exist only inside this machine."""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import ROOT, StateWatch, stop_process
from drapecell.core.bus import Bus, BusSettings, free_port

pytestmark = [pytest.mark.integration, pytest.mark.slow]  # whole sim-cell runs: `pytest -m slow`

HOST_SIDE, ARM_SIDE = "10.213.77.1", "10.213.77.2"  # a /30 on the test's own veth pair

RECIPE = (
    (ROOT / "examples" / "recipes" / "demo_move.yaml")
    .read_text()
    .replace(
        "params: {through: [over_mould_left], speed_fraction: 0.6}",
        "params: {through: [over_mould_left, over_mould_right, over_mould_left, over_mould_right], speed_fraction: 0.4}",
    )
)


def ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True)


@pytest.fixture
def arm_host():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = secrets.token_hex(3)
    ns, veth_host, veth_arm = f"dc-arm-{tag}", f"dch{tag}", f"dca{tag}"
    try:
        ip("netns", "add", ns)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create a network namespace here: {exc.stderr.decode().strip()}")
    try:
        ip("link", "add", veth_host, "type", "veth", "peer", "name", veth_arm)
        ip("link", "set", veth_arm, "netns", ns)
        ip("addr", "add", f"{HOST_SIDE}/30", "dev", veth_host)
        ip("link", "set", veth_host, "up")
        ip("netns", "exec", ns, "ip", "addr", "add", f"{ARM_SIDE}/30", "dev", veth_arm)
        ip("netns", "exec", ns, "ip", "link", "set", veth_arm, "up")
        ip("netns", "exec", ns, "ip", "link", "set", "lo", "up")
        yield ns, veth_host
    finally:
        subprocess.run(["ip", "link", "del", veth_host], capture_output=True)
        subprocess.run(["ip", "netns", "del", ns], capture_output=True)


def write_configs(tmp_path: Path, port: int) -> dict[str, Path]:
    common = "scouting: { multicast: { enabled: false } }, transport: { link: { tx: { lease: 1000, keep_alive: 4 } } }"
    files = {
        "router": f'{{ mode: "router", listen: {{ endpoints: ["tcp/127.0.0.1:{port}", "tcp/{HOST_SIDE}:{port}"] }}, {common} }}',
        "local": f'{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{port}"] }}, {common} }}',
        "arm": f'{{ mode: "client", connect: {{ endpoints: ["tcp/{HOST_SIDE}:{port}"] }}, {common} }}',
    }
    paths = {}
    for name, text in files.items():
        paths[name] = tmp_path / f"{name}.json5"
        paths[name].write_text(text)
    return paths


def test_cutting_the_arm_hosts_link_stops_the_arm_and_the_run(tmp_path, arm_host):
    ns, veth_host = arm_host
    configs = write_configs(tmp_path, free_port())
    recipe = tmp_path / "long.yaml"
    recipe.write_text(RECIPE)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    cli = [sys.executable, "-m", "drapecell.core.cli"]
    router = subprocess.Popen(
        [*cli, "router", "--zenoh", str(configs["router"])], env=env, stdout=open(tmp_path / "router.log", "w"), stderr=subprocess.STDOUT
    )
    arm = subprocess.Popen(
        [
            "ip",
            "netns",
            "exec",
            ns,
            *cli,
            "driver",
            "cobot",
            "--name",
            "arm",
            "--zenoh",
            str(configs["arm"]),
            "--initial-joints-deg",
            "0,-90,90,-90,-90,0",
        ],
        env=env,
        stdout=open(tmp_path / "arm.log", "w"),
        stderr=subprocess.STDOUT,
    )
    run = subprocess.Popen(
        [
            *cli,
            "run",
            str(recipe),
            "--zenoh",
            str(configs["local"]),
            "--monitor-zenoh",
            str(configs["local"]),
            "--runs-dir",
            str(tmp_path / "runs"),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    observer = None
    try:
        seen = []
        for line in run.stdout:
            seen.append(line)
            if "step 0 (move): moving" in line:
                break
        else:
            raise AssertionError("".join(seen) + (tmp_path / "arm.log").read_text())
        ip("link", "set", veth_host, "down")  # the arm's host drops off the cell network
        output, _ = run.communicate(timeout=60)
        assert run.returncode == 1, "".join(seen) + output
        assert "cobot/arm vanished" in output.replace("\n", " ")
        ip("link", "set", veth_host, "up")  # back on the network: what did the arm do meanwhile?
        observer = Bus.open(BusSettings(config_file=configs["local"]))
        watch = StateWatch(observer, "sim", "arm")
        state = watch.wait(lambda s: True, timeout_s=20, what="the arm's state after the link is back")
        assert state.mode == "protective_stop" and "heartbeat missing" in state.reason, state
        assert max(abs(v) for v in state.dq) < 1e-3
        watch.close()
    finally:
        if observer is not None:
            observer.close()
        for process in (run, arm, router):
            stop_process(process)
