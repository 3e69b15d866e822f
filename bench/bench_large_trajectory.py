"""Benchmark: a 200 s trajectory at 2 ms (100,000 samples) sent to a sim arm driver, as JSON and
as the binary frame, and the driver's own view of its safety heartbeat meanwhile.

    .venv/bin/python bench/bench_large_trajectory.py [--samples 100000] [--rounds 2]

A real safety monitor process publishes the heartbeat (100 Hz); the driver reports in every
state the largest interval between heartbeat arrivals since its previous state
(``heartbeat_gap_s``). For each encoding: the payload size, the time from sending to the Ack,
and the largest heartbeat interval from sending until half a second after the Ack, beside the
largest interval over an idle window of the same length measured just before (the machine's
own stalls). Jitter = largest interval − the 10 ms period. Figures depend on the machine's
load: they are printed, not asserted (tests/integration/test_wire_rules.py checks the rule).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.cell import Cell, trajectory_payload
from drapecell.core.messages import Ack, CobotState, alive_key, decode, device_key, encode
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.robot import load_robot

PERIOD_S = 0.01


class States:
    def __init__(self, bus: Bus) -> None:
        self.states: list[CobotState] = []
        self._cond = threading.Condition()
        self._sub = bus.subscribe(device_key("sim", "cobot", "arm", "state"), self._on)

    def _on(self, _key: str, payload: bytes) -> None:
        with self._cond:
            self.states.append(decode(CobotState, payload))
            self._cond.notify_all()

    def wait(self, predicate, timeout_s: float = 60.0) -> CobotState:
        with self._cond:
            if not self._cond.wait_for(lambda: self.states and predicate(self.states[-1]), timeout_s):
                raise SystemExit(f"timed out; last state {self.states[-1] if self.states else None}")
            return self.states[-1]

    def largest_gap(self, since: float, until: float) -> float:
        with self._cond:
            gaps = [s.heartbeat_gap_s for s in self.states if since < s.t <= until and s.heartbeat_gap_s is not None]
        return max(gaps) if gaps else float("nan")


def restamp(payload: bytes) -> bytes:
    """The payload with its header's ``t`` set to now (both encodings start ``{"v":1,"t":…,``)."""
    head, _, rest = payload.partition(b",")
    _, _, rest = rest.partition(b",")
    return head + b',"t":' + repr(time.time()).encode() + b"," + rest


def one(bus: Bus, cell: Cell, states: States, samples: int, encodings: list[str], direction: float) -> dict:
    robot = load_robot("ur10")
    idle = states.wait(lambda s: s.mode == "idle")
    start = np.asarray(idle.q)
    fraction = 0.0037 * 100_000 / samples
    traj = rest_to_rest(
        start, start + np.array([0.4, -0.3, 0.3, 0.2, 0.2, -0.3]) * direction, robot.limits.scaled(min(1.0, fraction)), 0.002
    )
    t0 = time.time()
    states.wait(lambda s: s.t > t0 + 1.5)  # an idle window to compare with
    payload = trajectory_payload(traj, None, encodings)  # stamped now: encoding JSON takes seconds
    payload = payload if isinstance(payload, bytes) else encode(payload)
    payload = restamp(payload)  # the sender's encoding time is not what is measured here
    sent = time.time()
    ack = decode(Ack, bus.request(device_key("sim", "cobot", "arm", "execute"), payload, timeout_s=60.0))
    acked = time.time()
    states.wait(lambda s: s.t > acked + 0.5)
    during = states.largest_gap(sent, acked + 0.5)
    window = acked + 0.5 - sent
    baseline = states.largest_gap(t0 + 1.5 - min(window, 1.4), t0 + 1.5)
    if ack.accepted:
        cell.cobot("arm").stop("bench round over")
    states.wait(lambda s: s.mode in ("protective_stop", "idle") and s.trajectory_id is None)
    if states.states[-1].mode == "protective_stop":
        cell.cobot("arm").reset()  # a stop command, or a latch the JSON round caused
    return {
        "encoding": "frame" if encodings != ["json"] else "json",
        "samples": traj.samples,
        "mb": len(payload) / 1e6,
        "ack_s": acked - sent,
        "accepted": ack.accepted,
        "reason": ack.reason,
        "during_ms": during * 1e3,
        "idle_ms": baseline * 1e3,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    bus = Bus.open(BusSettings.loopback())
    endpoint = bus.listen_endpoints()[0]
    tmp = Path(tempfile.mkdtemp(prefix="drapecell-bench-"))
    (tmp / "monitor.json").write_text(json.dumps({"cell": "sim"}))
    children = [
        subprocess.Popen(
            [sys.executable, "-m", "drapecell.core.safety.monitor", "--config", str(tmp / "monitor.json"), "--connect", endpoint],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ),
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "drapecell.core.cli",
                "driver",
                "cobot",
                "--name",
                "arm",
                "--cell",
                "sim",
                "--connect",
                endpoint,
                "--safety-timeout",
                "0.5",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        ),
    ]
    cell = Cell(bus, "sim")
    states = States(bus)
    try:
        cell.wait_alive([alive_key("sim", "cobot", "arm"), alive_key("sim", "safety", "monitor")], 120.0)
        states.wait(lambda s: s.mode == "idle" and s.reason == "")
        print(
            f"{'encoding':8} {'samples':>8} {'MB':>6} {'to Ack [s]':>10} {'gap while decoding [ms]':>24} "
            f"{'idle before [ms]':>17} {'jitter [ms]':>12}  outcome"
        )
        for k in range(2 * args.rounds):
            encodings = ["json"] if k % 2 == 0 else ["json", "f64le"]
            r = one(bus, cell, states, args.samples, encodings, 1.0 if k % 2 == 0 else -1.0)
            print(
                f"{r['encoding']:8} {r['samples']:8d} {r['mb']:6.1f} {r['ack_s']:10.3f} {r['during_ms']:24.1f} "
                f"{r['idle_ms']:17.1f} {r['during_ms'] - PERIOD_S * 1e3:12.1f}  "
                f"{'accepted' if r['accepted'] else 'refused: ' + r['reason']}",
                flush=True,
            )
    finally:
        for child in children:
            child.terminate()
            child.wait(timeout=10)
        states._sub.close()
        cell.close()
        bus.close()


if __name__ == "__main__":
    main()
