"""Soak: the sim cell running a recipe again and again for a bounded time, with scripted people
walking in and out, pauses and resumes, a driver restart and a monitor restart, counting what
must never happen.

    .venv/bin/python bench/soak.py [--minutes 60] [--recipe examples/recipes/omega_stringer_combined.yaml]
                                   [--json soak.json]

Each round is one ``drapecell run`` of the recipe: the first round plans it (the combined omega
recipe for a minute or two), later rounds run the plan cache's entry for it, as a shop's repeated
runs of one recipe do (``--recipe examples/recipes/demo_person.yaml`` is a light loop). A recipe without a scripted person gets one (walking in to 1.5 m of the arm's base
and out again). Rounds cycle through: a clean run; a pause (SIGUSR1) and resume (SIGUSR2) of the
runtime mid-motion; a driver restart (the arm's driver ended with SIGTERM mid-motion: the run
fails, the next round starts a fresh driver); a monitor restart (the monitor killed mid-motion:
the arm must be stopping within the heartbeat timeout, the next round starts a fresh monitor).
The soak watches the arm's state stream itself (its own session on the run's) and reads each run's
record. It stops by itself at the deadline (the round under way is finished first).

Counted, over all rounds:
- limit violations: a reported joint position outside the arm's limits, or a joint speed above
  its limit (1 % slack);
- spurious latches: a protective stop nothing injected explains (not a person, not the killed
  monitor, not a stop command or a shutting-down driver);
- missed heartbeats: heartbeat intervals, as the arm's driver saw them, longer than the timeout,
  and the largest interval;
- slow stops: an injected monitor kill after which the arm was not stopping within the heartbeat
  timeout + 50 ms, or not at rest within the timeout + the stop time + 0.25 s;
- memory growth per process: resident memory from its first sample after the cell was ready to
  its last, per process of each round (a round's processes live for that round);
- orphans: processes of a round still running 2 s after its runtime exited.

Exit 1 when a limit violation, a slow stop, an orphan or a spurious latch that is not a missed
heartbeat happened; missed heartbeats and memory growth are printed (a loaded machine can miss a
heartbeat; ``--strict`` fails on them too: more than 0 missed, or growth above 5 %).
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
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("clean", "pause-resume", "driver-restart", "monitor-restart")
MEMORY_GROWTH_LIMIT = 0.05


@dataclass
class Totals:
    rounds: int = 0
    moved: int = 0  # rounds in which the arm moved (a round that never did tests nothing)
    scenarios: dict[str, int] = field(default_factory=dict)
    outcomes: dict[str, int] = field(default_factory=dict)
    limit_violations: int = 0
    spurious_latches: int = 0
    spurious_reasons: list[str] = field(default_factory=list)
    missed_heartbeats: int = 0
    largest_heartbeat_gap_s: float = 0.0
    slow_stops: int = 0
    monitor_kill_stopping_s: list[float] = field(default_factory=list)
    memory_growth: dict[str, float] = field(default_factory=dict)  # process role → worst fraction
    orphans: int = 0
    people_stops: int = 0
    notes: list[str] = field(default_factory=list)


class Tap:
    """The arm's state stream, on a session of our own dialling the run's."""

    def __init__(self, endpoint: str, cell: str, arm: str) -> None:
        from drapecell.core.bus import Bus, BusSettings
        from drapecell.core.messages import CobotState, decode, device_key

        self.states: list = []
        self._lock = threading.Lock()
        self._decode = lambda p: decode(CobotState, p)
        self.bus = Bus.open(BusSettings.loopback(connect=[endpoint]))
        self._sub = self.bus.subscribe(device_key(cell, "cobot", arm, "state"), self._on)

    def _on(self, _key: str, payload: bytes) -> None:
        state = self._decode(payload)
        with self._lock:
            self.states.append((time.time(), state))

    def snapshot(self) -> list:
        with self._lock:
            return list(self.states)

    def close(self) -> None:
        self._sub.close()
        self.bus.close()


def with_person(recipe: Path, out: Path) -> Path:
    """The recipe, with a scripted person when it has none (paths stay relative to the original)."""
    from ruamel.yaml import YAML

    yaml = YAML(typ="rt")
    data = yaml.load(recipe.read_text(encoding="utf-8"))
    safety = data.setdefault("safety", {})
    if "scripted_person" not in safety:
        safety["scripted_person"] = {"path": [[-5.0, 0.4], [-1.5, 0.4]], "speed_m_s": 1.2, "start_after_s": 0.5, "dwell_s": 2.0}
    mould = data.get("mould")
    if mould is not None and "mesh" in mould:
        mould["mesh"] = str((recipe.parent / mould["mesh"]).resolve())
    with open(out, "w", encoding="utf-8") as f:
        yaml.dump(data, f)
    return out


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True


def _rss_bytes(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _events(run_dir: Path) -> list[dict]:
    path = run_dir / "events.jsonl"
    return [json.loads(l) for l in path.read_text().splitlines()] if path.exists() else []


def _started(run_dir: Path) -> dict[int, str]:
    out = {}
    for e in _events(run_dir):
        if e["event"].endswith("_started") and "pid" in e:
            out[e["pid"]] = e["event"].removesuffix("_started") + (f"-{e['kind']}" if "kind" in e else "")
    return out


def one_round(recipe: Path, runs_dir: Path, scenario: str, totals: Totals, timeout_s: float) -> None:
    from drapecell.core.limits import SAFETY_TIMEOUT_S, STOP_TIME_S
    from drapecell.core.robot import load_robot

    limits = load_robot("ur10").limits
    process = subprocess.Popen(
        [sys.executable, "-m", "drapecell.core.cli", "run", str(recipe), "--runs-dir", str(runs_dir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    moving = threading.Event()

    def read() -> None:
        for line in process.stdout:
            lines.append(line)
            if "): moving" in line:
                moving.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    tap, run_dir, rss, injected_at = None, None, {}, None
    deadline = time.monotonic() + timeout_s
    try:
        while not moving.wait(0.2):
            if process.poll() is not None or time.monotonic() > deadline:
                break
        run_dir = next((Path(l.split("recording to", 1)[1].strip()) for l in lines if "recording to" in l), None)
        if run_dir is None or not moving.is_set():
            totals.notes.append(f"round {totals.rounds}: the run never moved: {''.join(lines[-3:]).strip()}")
            return
        totals.moved += 1
        pids = _started(run_dir)
        driver = next(p for p, role in pids.items() if role == "driver-cobot")
        args = Path(f"/proc/{driver}/cmdline").read_bytes().split(b"\0")
        tap = Tap(args[args.index(b"--connect") + 1].decode(), "sim", "arm")
        threading.Event().wait(1.0)  # into the motion (the scenario's timing, not synchronisation)
        for pid in pids:
            rss.setdefault(pid, []).append(_rss_bytes(pid))
        if scenario == "pause-resume":
            process.send_signal(signal.SIGUSR1)
            threading.Event().wait(1.5)
            process.send_signal(signal.SIGUSR2)
        elif scenario == "driver-restart":
            injected_at = time.time()
            os.kill(driver, signal.SIGTERM)
        elif scenario == "monitor-restart":
            monitor = next(p for p, role in pids.items() if role == "safety")
            injected_at = time.time()
            os.kill(monitor, signal.SIGKILL)
        while process.poll() is None and time.monotonic() < deadline:
            for pid in pids:
                rss.setdefault(pid, []).append(_rss_bytes(pid))
            threading.Event().wait(1.0)
        if process.poll() is None:
            totals.notes.append(f"round {totals.rounds}: the run did not end within {timeout_s:.0f} s; killed")
            process.kill()
        process.wait()
        exited = time.monotonic()
        left = [p for p in pids if not _gone(p)]
        while left and time.monotonic() < exited + 2.0:
            threading.Event().wait(0.05)
            left = [p for p in left if not _gone(p)]
        totals.orphans += len(left)
        for pid in left:
            totals.notes.append(f"round {totals.rounds}: orphan {pids[pid]} (pid {pid}); killed")
            os.kill(pid, signal.SIGKILL)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        reader.join(timeout=5)
        states = tap.snapshot() if tap is not None else []
        if tap is not None:
            tap.close()
    outcome = next((l.strip() for l in reversed(lines) if l.startswith("run ") and "record" not in l), "run ?")
    status = outcome.split()[1].rstrip(":") if len(outcome.split()) > 1 else "?"
    totals.outcomes[status] = totals.outcomes.get(status, 0) + 1
    expected_failure = scenario in ("driver-restart", "monitor-restart")
    if (status == "succeeded") == expected_failure:
        totals.notes.append(f"round {totals.rounds} ({scenario}): {outcome}")
    # --- what the arm did -------------------------------------------------------------------
    pids = _started(run_dir)
    for pid, samples in rss.items():
        values = [v for v in samples if v]
        if len(values) >= 2:
            role = pids.get(pid, str(pid))
            totals.memory_growth[role] = max(totals.memory_growth.get(role, -1.0), (values[-1] - values[0]) / values[0])
    latched_before = False
    for k, (_received, s) in enumerate(states):
        q, dq = np.asarray(s.q), np.asarray(s.dq)
        if np.any(q < limits.lower - 1e-6) or np.any(q > limits.upper + 1e-6) or np.any(np.abs(dq) > limits.max_velocity * 1.01):
            totals.limit_violations += 1
        if s.heartbeat_gap_s is not None:
            totals.largest_heartbeat_gap_s = max(totals.largest_heartbeat_gap_s, s.heartbeat_gap_s)
            totals.missed_heartbeats += s.heartbeat_gap_s > SAFETY_TIMEOUT_S
        latched = s.mode in ("stopping", "protective_stop")
        if latched and not latched_before:
            reason = s.reason
            explained = (
                "protective" in reason
                or "person" in reason
                or "separation" in reason
                or "stop requested" in reason
                or "shutting down" in reason
                or "runtime vanished" in reason
                or (scenario == "monitor-restart" and injected_at is not None and s.t >= injected_at)
            )
            if "safety stop" in reason and "heartbeat" not in reason:
                explained = True  # the monitor said stop: a person close, by the SSM verdict
                totals.people_stops += 1
            if not explained:
                totals.spurious_latches += 1
                totals.spurious_reasons.append(reason)
        latched_before = latched
    if scenario == "monitor-restart" and injected_at is not None:
        after = [s for _r, s in states if s.t >= injected_at]
        stopping = next((s for s in after if s.mode in ("stopping", "protective_stop")), None)
        rest = next((s for s in after if s.mode == "protective_stop" and np.max(np.abs(s.dq)) < 1e-3), None)
        if stopping is None or rest is None:
            totals.slow_stops += 1
            totals.notes.append(f"round {totals.rounds}: after the monitor kill the arm never came to rest on the stream")
        else:
            totals.monitor_kill_stopping_s.append(stopping.t - injected_at)
            if stopping.t - injected_at > SAFETY_TIMEOUT_S + 0.05 or rest.t - injected_at > SAFETY_TIMEOUT_S + STOP_TIME_S + 0.25:
                totals.slow_stops += 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="how long to run rounds (the last is finished)")
    parser.add_argument("--recipe", type=Path, default=ROOT / "examples" / "recipes" / "omega_stringer_combined.yaml")
    parser.add_argument("--round-timeout", type=float, default=600.0, help="a round that runs longer is killed [s]")
    parser.add_argument("--json", type=Path, default=None, help="write the totals here")
    parser.add_argument("--strict", action="store_true", help="fail on missed heartbeats and memory growth too")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help=f"the rounds' cycle, from {', '.join(SCENARIOS)}")
    args = parser.parse_args(argv)
    cycle = [c.strip() for c in args.scenarios.split(",") if c.strip()]
    if not cycle or any(c not in SCENARIOS for c in cycle):
        parser.error(f"--scenarios: choose from {', '.join(SCENARIOS)}")
    work = Path(tempfile.mkdtemp(prefix="drapecell-soak-"))
    recipe = with_person(args.recipe, work / args.recipe.name)
    totals = Totals()
    end = time.monotonic() + args.minutes * 60.0
    print(f"soak: {args.recipe.name} for {args.minutes:g} min; records in {work}", flush=True)
    while time.monotonic() < end:
        scenario = cycle[totals.rounds % len(cycle)]
        started = time.monotonic()
        one_round(recipe, work / "runs", scenario, totals, args.round_timeout)
        totals.rounds += 1
        totals.scenarios[scenario] = totals.scenarios.get(scenario, 0) + 1
        print(
            f"round {totals.rounds} ({scenario}, {time.monotonic() - started:.0f} s): outcomes {totals.outcomes}, "
            f"violations {totals.limit_violations}, spurious latches {totals.spurious_latches}, "
            f"largest heartbeat gap {totals.largest_heartbeat_gap_s * 1e3:.0f} ms, orphans {totals.orphans}",
            flush=True,
        )
    growth = max(totals.memory_growth.values(), default=0.0)
    kills = totals.monitor_kill_stopping_s
    print(f"rounds {totals.rounds} {totals.scenarios}, {totals.moved} moved the arm; outcomes {totals.outcomes}")
    print(
        f"limit violations {totals.limit_violations}; spurious latches {totals.spurious_latches} {totals.spurious_reasons[:3]}; "
        f"people stops {totals.people_stops}"
    )
    print(
        f"missed heartbeats {totals.missed_heartbeats} (largest interval {totals.largest_heartbeat_gap_s * 1e3:.1f} ms); "
        f"slow stops {totals.slow_stops}; monitor kill → arm stopping "
        f"{', '.join(f'{s * 1e3:.0f}' for s in kills) or '-'} ms"
    )
    print(
        "memory growth per process (first → last sample of a round, worst round): "
        + ", ".join(f"{role} {g * 100:+.1f} %" for role, g in sorted(totals.memory_growth.items()))
    )
    print(f"orphans {totals.orphans}")
    for note in totals.notes:
        print(f"note: {note}")
    if args.json is not None:
        args.json.write_text(json.dumps(asdict(totals), indent=2))
    real = [totals.limit_violations, totals.slow_stops, totals.orphans, sum("heartbeat" not in r for r in totals.spurious_reasons)]
    if args.strict:
        real += [totals.missed_heartbeats, growth > MEMORY_GROWTH_LIMIT]
    if totals.moved == 0:
        print("soak FAILED: no round got as far as moving the arm")
        return 1
    if any(real):
        print("soak FAILED")
        return 1
    print("soak passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
