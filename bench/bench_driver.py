"""Benchmark: the sim cobot driver's 500 Hz loop timing and the query-to-ack latency of a
trajectory command, each beside a bare zenoh round trip measured in the same run.

    .venv/bin/python bench/bench_driver.py [--seconds 10] [--trials 60]

The driver runs in its own process (as in a cell); the loop's tick lateness is measured inside
it while it executes a trajectory and publishes state. Figures vary with machine load: they are
printed, not asserted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

import numpy as np

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.cell import Cell, to_message
from drapecell.core.messages import Ack, Command, alive_key, decode, device_key, encode, SafetyState, safety_state_key
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.motion.trajectory import hold
from drapecell.core.robot import load_robot

HOME = np.radians([0.0, -90.0, 90.0, -90.0, -90.0, 0.0])


def probe(endpoint: str, seconds: float) -> None:
    """Child process: a real CobotNode on a sim arm, plus a bare echo queryable; prints tick stats."""
    from drapecell.drivers.cobot.node import CobotNode
    from drapecell.drivers.cobot.sim import SimArm

    robot = load_robot("ur10")
    bus = Bus.open(BusSettings.loopback(connect=[endpoint]))
    bus.serve("bench/echo", lambda payload: Ack(accepted=True))
    node = CobotNode(bus, "sim", "arm", SimArm(robot, HOME, 0.002), robot)
    node.start()
    done = threading.Event()
    bus.serve("bench/report", lambda payload: Ack(accepted=True, reason=json.dumps(list(node.tick_lateness_s)[-int(seconds * 500) :])))
    bus.serve("bench/quit", lambda payload: (done.set(), Ack(accepted=True))[1])
    done.wait(600)
    node.shutdown()
    bus.close()


def stop_and_reset(arm) -> None:
    """Stop (latches), wait for a state sent after the stop that shows it latched, reset."""
    seq = arm.wait_state().seq
    arm.stop("bench")
    while not ((state := arm.wait_state()).seq > seq and state.mode == "protective_stop"):
        time.sleep(0.002)
    arm.reset()


def percentiles(values_s: list[float]) -> str:
    v = np.asarray(values_s) * 1e6
    return f"p50 {np.percentile(v, 50):8.1f} µs   p99 {np.percentile(v, 99):8.1f} µs   max {v.max():8.1f} µs"


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=10.0, help="loop-timing window while moving")
    parser.add_argument("--trials", type=int, default=60, help="acks per payload size")
    parser.add_argument("--probe", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.probe:
        probe(args.probe, args.seconds)
        return

    robot = load_robot("ur10")
    bus = Bus.open(BusSettings.loopback())
    child = subprocess.Popen([sys.executable, __file__, "--probe", bus.listen_endpoints()[0], "--seconds", str(args.seconds)])
    heartbeat_stop = threading.Event()

    def heartbeat() -> None:
        pub = bus.publisher(safety_state_key("sim"))
        seq = 0
        while not heartbeat_stop.is_set():
            seq += 1
            pub.put(SafetyState(seq=seq, speed_scale=1.0, stop=False, zone="clear", separation_required=0.0))
            heartbeat_stop.wait(0.01)

    threading.Thread(target=heartbeat, daemon=True).start()
    cell = Cell(bus, "sim")
    try:
        cell.wait_alive([alive_key("sim", "cobot", "arm")], 30.0)
        arm = cell.cobot("arm")
        arm.wait_state()
        time.sleep(0.3)  # let the first heartbeats reach the driver before commanding it

        # 1. loop timing while executing a long move and publishing state
        q0 = np.asarray(arm.wait_state().q)
        swing = q0 + np.array([0.6, -0.3, 0.4, 0.3, -0.3, 0.8])
        moves = rest_to_rest(q0, swing, robot.limits.scaled(0.3), 0.002)
        moves = moves.then(rest_to_rest(swing, q0, robot.limits.scaled(0.3), 0.002))
        key = device_key("sim", "cobot", "arm", "execute")
        ack = bus.command(key, to_message(moves))
        assert ack.accepted, ack.reason
        time.sleep(min(args.seconds, moves.duration))
        report = decode(Ack, bus.request("bench/report", Command()))
        lateness = json.loads(report.reason)
        print(f"driver 500 Hz loop, tick lateness over {len(lateness)} ticks while moving:")
        print(f"    {percentiles(lateness)}")
        stop_and_reset(arm)

        # 2. query-to-ack latency, beside a bare round trip of the same payload
        print(f"query-to-ack latency, {args.trials} trials each (bare = zenoh get to a queryable that replies at once):")
        for samples in (100, 1000):
            trajectory = hold(robot.joint_names, np.asarray(arm.wait_state().q), 0.002, robot.limits, samples)
            bare, acked = [], []
            for _ in range(args.trials):
                trajectory.id = f"bench-{samples}-{len(acked)}"
                payload = encode(to_message(trajectory))
                t0 = time.perf_counter()
                bus.request("bench/echo", payload)
                bare.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                ack = bus.command(key, payload)
                acked.append(time.perf_counter() - t0)
                assert ack.accepted, ack.reason
                stop_and_reset(arm)
            ratio = np.median(acked) / np.median(bare)
            print(f"  {samples:5d} samples ({len(payload) / 1024:6.1f} KiB): trajectory ack {percentiles(acked)}")
            print(f"  {'':5s}          {'':6s}        bare round trip {percentiles(bare)}   median ratio {ratio:.1f}×")
    finally:
        try:
            bus.request("bench/quit", Command(), timeout_s=2.0)
        except Exception:  # noqa: BLE001 - the probe may already be gone
            child.kill()
        heartbeat_stop.set()
        child.wait(timeout=30)
        cell.close()
        bus.close()


if __name__ == "__main__":
    main()
