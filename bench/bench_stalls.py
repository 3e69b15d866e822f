"""Benchmark: can this machine hold the cell's 0.1 s safety heartbeat? Wake-up stalls per CPU.

    .venv/bin/python bench/bench_stalls.py [--seconds 120] [--load 2]

A driver latches a protective stop when the monitor's heartbeat is older than its timeout, so a
machine that cannot run the monitor (or a driver) for that long stops the cell. One probe per CPU,
pinned to it and at the drivers' real-time priority (``core.realtime``), sleeps 1 ms at a time
and records every wake-up later than 20 ms; one more at that priority on any CPU runs as the
monitor and the drivers do, and one at normal priority is the baseline measured in the same run. ``--load N`` runs N busy processes at normal priority beside them, as
planning does. Stalls seen by every pinned probe at once are the whole machine pausing (a
virtual machine's host, or a kernel section that nothing preempts): no priority helps there.

Figures depend on the machine and its neighbours: they are printed, not asserted. On a cell PC
expect no stall near the timeout (a PREEMPT_RT kernel, no memory ballooning); see the README.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from drapecell.core.limits import SAFETY_TIMEOUT_S

REPORT_S = 0.020  # wake-ups later than this are recorded


def probe(cpu: int | None, seconds: float, realtime: bool) -> None:
    """Child: sleep 1 ms at a time; print the late wake-ups as JSON [start (UNIX s), length (s)]."""
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    got = "normal priority"
    if realtime:
        from drapecell.core.realtime import claim_realtime

        got = claim_realtime()
    stalls, wakes = [], 0
    end = time.monotonic() + seconds
    last = time.monotonic()
    while last < end:
        time.sleep(0.001)
        now = time.monotonic()
        wakes += 1
        if now - last > REPORT_S:
            stalls.append([time.time() - (now - last), now - last])
        last = now
    print(json.dumps({"cpu": cpu, "scheduling": got, "wakes": wakes, "stalls": stalls}), flush=True)


def busy(seconds: float) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x = (x * 31 + 7) % 1_000_003


def coincident(runs: list[dict]) -> list[tuple[float, float]]:
    """Stalls that every pinned probe saw overlapping in time: (start, shortest length)."""
    if len(runs) < 2:
        return []
    together = []
    for start, length in runs[0]["stalls"]:
        lengths = [length]
        for other in runs[1:]:
            overlap = [l for s, l in other["stalls"] if s < start + length and start < s + l]
            if not overlap:
                break
            lengths.append(max(overlap))
        else:
            together.append((start, min(lengths)))
    return together


def summary(run: dict, seconds: float) -> str:
    lengths = sorted(l for _, l in run["stalls"])
    worst = lengths[-1] if lengths else 0.0
    over = sum(l > SAFETY_TIMEOUT_S for l in lengths)
    return (
        f"{len(lengths):4d} wake-ups > {REPORT_S * 1e3:.0f} ms, {over:3d} > the {SAFETY_TIMEOUT_S:.1f} s timeout "
        f"({over / seconds * 60:.2f}/min), worst {worst * 1e3:6.1f} ms = {worst / SAFETY_TIMEOUT_S:.2f} × timeout"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--load", type=int, default=0, help="busy processes at normal priority beside the probes")
    parser.add_argument("--probe", nargs=3, metavar=("CPU", "SECONDS", "RT"), help=argparse.SUPPRESS)
    parser.add_argument("--busy", type=float, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.probe:
        cpu, seconds, rt = args.probe
        probe(None if cpu == "-" else int(cpu), float(seconds), rt == "1")
        return
    if args.busy:
        busy(args.busy)
        return
    cpus = sorted(os.sched_getaffinity(0))
    me = [sys.executable, __file__]
    loads = [subprocess.Popen(me + ["--busy", str(args.seconds + 2)]) for _ in range(args.load)]
    probes = [subprocess.Popen(me + ["--probe", str(c), str(args.seconds), "1"], stdout=subprocess.PIPE, text=True) for c in cpus]
    for rt in ("1", "0"):  # as the monitor and drivers run (any CPU, real-time), and the baseline
        probes.append(subprocess.Popen(me + ["--probe", "-", str(args.seconds), rt], stdout=subprocess.PIPE, text=True))
    print(f"{len(cpus)} CPUs, {args.seconds:.0f} s, {args.load} busy processes beside the probes …", flush=True)
    runs = [json.loads(p.communicate()[0]) for p in probes]
    for p in loads:
        p.wait()
    pinned, free, baseline = runs[:-2], runs[-2], runs[-1]
    for run in pinned:
        print(f"pinned to cpu {run['cpu']}, {run['scheduling']}: {summary(run, args.seconds)}")
    print(f"any cpu, {free['scheduling']} (as the monitor and drivers run): {summary(free, args.seconds)}")
    print(f"baseline, any cpu, normal priority: {summary(baseline, args.seconds)}")
    together = coincident(pinned)
    worst = max((l for _, l in together), default=0.0)
    print(
        f"whole-machine pauses (every pinned probe stalled at once): {len(together)}, worst {worst * 1e3:.1f} ms; "
        f"{sum(l > SAFETY_TIMEOUT_S for _, l in together)} longer than the timeout"
    )


if __name__ == "__main__":
    main()
