"""Benchmark: reaction time from a person entering the protective zone (the Humans message is
published) to the cobot's state showing the stop, beside a bare zenoh publish → echo → receive
round trip between two processes measured in the same run.

    .venv/bin/python bench/bench_safety.py [--trials 200] [--beside-soak]

``--beside-soak`` measures with a soak of the sim cell running beside it (bench/soak.py with the
light recipe: a whole cell of processes planning, moving, being faulted), as a cell under load.

Real processes: the sim cobot driver and the safety monitor, on a loopback session. The chain
measured is detector message → monitor verdict → SafetyState → driver latch → CobotState.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.cell import Cell
from drapecell.core.errors import DriverError
from drapecell.core.limits import HUMAN_SPEED_M_S
from drapecell.core.messages import CobotState, Humans, Person, alive_key, decode, device_key, humans_key

ECHO = """
import sys, threading
from drapecell.core.bus import Bus, BusSettings
bus = Bus.open(BusSettings.loopback(connect=[sys.argv[1]]))
bus.subscribe("bench/ping", lambda k, p: bus.put("bench/pong", p))
threading.Event().wait(float(sys.argv[2]))
bus.close()
"""


def person(x: float) -> Humans:
    return Humans(people=[Person(id="p", points=[[x, 0.2, 1.0]])], sensor="bench")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--trials", type=int, default=200)
    parser.add_argument("--beside-soak", action="store_true", help="run bench/soak.py (light recipe) beside the measurement")
    args = parser.parse_args()
    soak = None
    if args.beside_soak:  # its own process group: ended with everything it started
        soak = subprocess.Popen(
            [
                sys.executable,
                str(Path(__file__).with_name("soak.py")),
                "--minutes",
                "600",
                "--recipe",
                str(Path(__file__).resolve().parents[1] / "examples" / "recipes" / "demo_person.yaml"),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
    bus = Bus.open(BusSettings.loopback())
    endpoint = bus.listen_endpoints()[0]
    workdir = Path(tempfile.mkdtemp())
    config = workdir / "monitor.json"
    config.write_text(json.dumps({"cell": "sim", "person_sources": ["bench"]}))
    children = [
        subprocess.Popen([sys.executable, "-m", "drapecell.core.safety.monitor", "--config", str(config), "--connect", endpoint]),
        subprocess.Popen([sys.executable, "-m", "drapecell.core.cli", "driver", "cobot", "--connect", endpoint]),
        subprocess.Popen([sys.executable, "-c", ECHO, endpoint, "600"]),
    ]
    far, near = person(6.0), person(0.9)
    stop_flag = threading.Event()

    def keep_reporting() -> None:  # a detector reports continuously (the monitor stops on silence)
        while not stop_flag.is_set():
            bus.put(humans_key("sim"), current[0])
            stop_flag.wait(1 / 30)

    current = [far]
    threading.Thread(target=keep_reporting, daemon=True).start()
    cell = Cell(bus, "sim")
    got = threading.Condition()
    stopped_at: list[float] = []
    pong_at: list[float] = []

    def on_state(_k: str, payload: bytes) -> None:
        state = decode(CobotState, payload)
        if state.mode in ("stopping", "protective_stop"):
            with got:
                if not stopped_at:
                    stopped_at.append(time.perf_counter())
                got.notify_all()

    def on_pong(_k: str, _p: bytes) -> None:
        with got:
            pong_at.append(time.perf_counter())
            got.notify_all()

    bus.subscribe(device_key("sim", "cobot", "arm", "state"), on_state)
    bus.subscribe("bench/pong", on_pong)
    try:
        cell.wait_alive([alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 30.0)
        arm = cell.cobot("arm")
        arm.wait_state()
        reactions, bare = [], []
        payload = b'{"x":' + b"0" * 64 + b"}"
        for trial in range(args.trials + 10):
            current[0] = far
            while True:  # wait until the driver accepts a reset (it has seen the monitor say clear)
                try:
                    arm.reset()
                    break
                except DriverError:
                    with got:
                        got.wait(0.01)
            with got:
                stopped_at.clear()
            while arm.wait_state().mode != "idle":
                with got:
                    got.wait(0.01)
            with got:
                stopped_at.clear()
                current[0] = near
                t0 = time.perf_counter()
                bus.put(humans_key("sim"), near)
                while not stopped_at:
                    got.wait(2.0)
                if trial >= 10:  # the first ones warm up caches and routes
                    reactions.append(stopped_at[0] - t0)
                pong_at.clear()
                t0 = time.perf_counter()
                bus.put("bench/ping", payload)
                while not pong_at:
                    got.wait(2.0)
                if trial >= 10:
                    bare.append(pong_at[0] - t0)
        r, b = np.asarray(reactions) * 1e3, np.asarray(bare) * 1e3
        beside = "; a soak of the sim cell running beside" if soak is not None else ""
        print(f"reaction: person in the protective zone → cobot state shows the stop, {len(r)} trials (arm idle{beside}):")
        print(f"    p50 {np.percentile(r, 50):6.2f} ms   p99 {np.percentile(r, 99):6.2f} ms   max {r.max():6.2f} ms")
        print("bare zenoh publish → echo process → receive, same run:")
        print(
            f"    p50 {np.percentile(b, 50):6.2f} ms   p99 {np.percentile(b, 99):6.2f} ms   max {b.max():6.2f} ms"
            f"   (reaction/bare median ratio {np.median(r) / np.median(b):.1f}×)"
        )
        print(
            f"separation that latency costs at {HUMAN_SPEED_M_S} m/s: p50 {np.percentile(r, 50) * HUMAN_SPEED_M_S:.1f} mm, "
            f"p99 {np.percentile(r, 99) * HUMAN_SPEED_M_S:.1f} mm, max {r.max() * HUMAN_SPEED_M_S:.1f} mm"
        )
    finally:
        stop_flag.set()
        if soak is not None:
            os.killpg(soak.pid, signal.SIGTERM)
            soak.wait(timeout=30)
        for child in children:
            child.terminate()
        for child in children:
            child.wait(timeout=10)
        cell.close()
        bus.close()


if __name__ == "__main__":
    main()
