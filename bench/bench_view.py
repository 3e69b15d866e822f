"""Benchmark: what the live view costs a run. The same sim run (demo_move) with and without
``--view`` (recording to an .rrd file), alternating, measured the same way:

- heartbeat jitter: the SafetyState inter-arrival times at a probe session that joins the sim
  cell at its printed endpoint (present in both cases), against the nominal 10 ms, and the
  monitor's own send intervals from the run record (sender clock)
- the arm's state stream inter-arrival times at the same probe (nominal 8 ms)
- CPU seconds of the whole run (runtime, drivers, monitor, and the viewer where there is one)
- the view's lag: how old a state is when the viewer draws it (from the viewer's own log)

    .venv/bin/python bench/bench_view.py [--rounds 2]

Figures depend on the machine's load; they are printed, never asserted.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from drapecell.core.bus import Bus, BusSettings
from drapecell.core.messages import key, safety_state_key

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "examples" / "recipes" / "demo_move.yaml"


def children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def one_run(workdir: Path, view: bool) -> dict:
    runs = workdir / ("runs_view" if view else "runs_plain")
    args = [sys.executable, "-m", "drapecell.core.cli", "run", str(RECIPE), "--runs-dir", str(runs)]
    if view:
        args += ["--view", "--view-to", str(workdir / f"view_{time.monotonic_ns()}.rrd")]
    cpu0 = children_cpu_s()
    process = subprocess.Popen(
        args, cwd=workdir, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"}
    )
    arrivals: dict[str, list[float]] = {"safety": [], "state": []}
    lock = threading.Lock()
    probe = None
    run_dir = None
    moving: dict[str, list[float]] = {"safety": [], "state": []}  # a run that prints no outcome line measured nothing
    for line in process.stdout:
        match = re.search(r"on zenoh (tcp/127\.0\.0\.1:\d+)", line)
        if match and probe is None:
            probe = Bus.open(BusSettings.loopback(connect=[match.group(1)]))

            def arrived(kind):
                def on(_key, _payload):
                    now = time.monotonic()
                    with lock:
                        arrivals[kind].append(now)

                return on

            probe.subscribe(safety_state_key("sim"), arrived("safety"))
            probe.subscribe(f"{key('sim', 'cobot')}/*/state", arrived("state"))
        if "recording to" in line:
            run_dir = Path(line.split("recording to", 1)[1].strip())
        if "step 0 (move): moving" in line:
            with lock:  # measure while the arm moves (and the viewer draws), not while the cell starts
                for v in arrivals.values():
                    v.clear()
        if line.startswith("run "):
            with lock:
                moving = {k: list(v) for k, v in arrivals.items()}
    process.wait()
    if probe is not None:
        probe.close()
    result = {"rc": process.returncode, "cpu_s": children_cpu_s() - cpu0, "run_dir": run_dir}
    for kind, times in moving.items():
        result[kind] = np.diff(np.asarray(times)) * 1000.0  # ms
    if process.returncode != 0 or not (run_dir / "safety.npz").is_file():
        return result
    safety = np.load(run_dir / "safety.npz")
    result["sent"] = np.diff(np.sort(safety["t"])) * 1000.0
    result["lag_ms"] = None
    log = run_dir / "processes" / "viewer.log"
    if log.is_file():
        match = re.search(r"drawn ([\d.]+) ms \(median\) and ([\d.]+) ms \(p99\)", log.read_text())
        if match:
            result["lag_ms"] = (float(match.group(1)), float(match.group(2)))
    return result


def describe(intervals_ms: np.ndarray, nominal_ms: float) -> str:
    if len(intervals_ms) < 2:
        return "no samples"
    jitter = intervals_ms - nominal_ms
    return (
        f"n={len(intervals_ms):5d}  std {np.std(jitter):5.2f} ms  p99 {np.percentile(intervals_ms, 99):6.2f} ms  "
        f"max {intervals_ms.max():6.1f} ms  > 20 ms: {int((intervals_ms > 20).sum())}"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rounds", type=int, default=2, help="pairs of runs (without, with the view)")
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="bench_view_"))
    results = {False: [], True: []}
    for r in range(args.rounds):
        for view in (False, True):
            res = one_run(workdir, view)
            if res["rc"] != 0:
                print(f"round {r} view={view}: the run failed (rc {res['rc']}), left out; record {res['run_dir']}")
            else:
                results[view].append(res)
    if not results[False] or not results[True]:
        raise SystemExit("no pair of successful runs to compare (is the machine overloaded? see the records)")
    for view in (False, True):
        runs = results[view]
        joined = {k: np.concatenate([r[k] for r in runs]) for k in ("safety", "state", "sent")}
        each = ", ".join(f"{r['cpu_s']:.1f}" for r in runs)
        print(
            f"{'with the view   ' if view else 'without the view'}: CPU per run {np.mean([r['cpu_s'] for r in runs]):5.1f} s (runs: {each})"
        )
        print(f"  heartbeat at a probe      {describe(joined['safety'], 10.0)}")
        print(f"  heartbeat sent (monitor)  {describe(joined['sent'], 10.0)}")
        print(f"  arm state at a probe      {describe(joined['state'], 8.0)}")
        lags = [r["lag_ms"] for r in runs if r["lag_ms"]]
        if lags:
            print(
                f"  view lag: median {np.mean([l[0] for l in lags]):.0f} ms, p99 {np.mean([l[1] for l in lags]):.0f} ms "
                "(a state's age when the viewer draws it; it draws in 0.1 s batches)"
            )
    plain = np.mean([r["cpu_s"] for r in results[False]])
    viewed = np.mean([r["cpu_s"] for r in results[True]])
    print(f"the view's CPU: {viewed - plain:+.1f} s per run ({(viewed / plain - 1) * 100:+.0f} % of the run without it)")


if __name__ == "__main__":
    main()
