"""The cobot/ur_rtde driver against the stand-in UR controller (tests/hardware/ur_controller.py):
a recipe's trajectories streamed at 500 Hz (e-Series) and 125 Hz (CB3), then a protective stop and
a heartbeat loss on the e-Series.

Prints, per rate: the servoJ stream's arrival period at the controller (mean, |interval − period|
p50/p99/max), the arm's following error to the servoJ target (raw: includes the lookahead lag the
driver asks for) and to the target of one lookahead earlier, and each trajectory's end error; then
how long after the controller sent a protective stop the driver's fault reached the bus, and how
long after the heartbeat stopped the controller received servoStop, with the arm's speed then.

The controller is a stand-in (kinematic arm, Python cycle), so the figures measure the driver,
ur-rtde and this machine, not a UR's servo. Run: .venv/bin/python bench/bench_ur_rtde.py
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "tests"), str(ROOT / "tests" / "hardware")]

from conftest import TEST_SAFETY_TIMEOUT_S, Heartbeat, StateWatch, start_process, stop_process  # noqa: E402
from ur_controller import ControllerProcess, driver_args  # noqa: E402

from drapecell.core.bus import Bus, BusSettings  # noqa: E402
from drapecell.core.cell import Cell  # noqa: E402
from drapecell.core.messages import CobotState, alive_key, decode, device_key  # noqa: E402
from drapecell.core.skill import Control, Status  # noqa: E402

LOOKAHEAD_S = 0.1
RECIPE = ROOT / "examples" / "recipes" / "demo_move.yaml"


def planned_trajectories() -> list:
    from drapecell.core.planning import initial_joints, plan_steps
    from drapecell.core.recipe import load_recipe
    from drapecell.core.runtime import plugin_host_for

    host = plugin_host_for(RECIPE)
    recipe = load_recipe(RECIPE, host=host)
    start = initial_joints(recipe)
    plans = plan_steps(recipe, {"arm": start}, host)
    return [t for p in plans for t in p.trajectories], np.asarray(start)


def start_cell(flavour: str, q0, bus: Bus, log: Path):
    controller = ControllerProcess(flavour, q0=list(map(float, q0)), unlock_delay_s=0.3)
    heartbeat = Heartbeat(bus)
    process = start_process(driver_args(controller.host, LOOKAHEAD_S, TEST_SAFETY_TIMEOUT_S, bus.listen_endpoints()[0]), log)
    cell = Cell(bus, "sim")
    watch = StateWatch(bus, "sim", "arm")
    cell.wait_alive(
        [alive_key("sim", "cobot", "arm")], 120.0, lambda: "" if process.poll() is None else f"driver exited: {log.read_text()}"
    )
    watch.wait(lambda s: s.mode == "idle" and s.reason == "", timeout_s=30.0, what="idle")
    return controller, heartbeat, process, cell, watch


def execute(cell: Cell, watch: StateWatch, traj):
    """Execute as the runtime does: a heartbeat gap this (loaded) machine caused while the arm stood
    idle latches the driver; reset once, on the console, and go on."""
    from drapecell.core.errors import DriverError

    try:
        return cell.cobot("arm").execute(traj, Control())
    except DriverError as exc:
        if "heartbeat missing" not in str(exc):
            raise
        print(f"  (idle heartbeat gap, reset: {exc})")
        watch.wait(lambda s: s.mode == "protective_stop", what="latched")
        cell.cobot("arm").reset()
        return cell.cobot("arm").execute(traj, Control())


def tracking(samples, lookahead_s: float) -> dict[str, float]:
    t = np.array([s[0] for s in samples])
    q = np.array([s[1] for s in samples])
    target = np.array([s[2] for s in samples])
    raw = np.max(np.abs(q - target), axis=1)
    # against the target of one lookahead earlier (the lag servoJ's smoothing is asked for)
    idx = np.searchsorted(t, t - lookahead_s)
    ok = idx > 0
    lagged = np.max(np.abs(q[ok] - target[idx[ok] - 1]), axis=1) if ok.any() else np.zeros(1)
    return {
        "raw_p99_rad": float(np.percentile(raw, 99)),
        "raw_max_rad": float(raw.max()),
        "lagged_p99_rad": float(np.percentile(lagged, 99)),
        "lagged_max_rad": float(lagged.max()),
    }


def stream(flavour: str, trajectories, q0, tmp: Path) -> None:
    with Bus.open(BusSettings.loopback()) as bus:
        controller, heartbeat, process, cell, watch = start_cell(flavour, q0, bus, tmp / f"driver-{flavour}.log")
        try:
            t0 = time.monotonic()
            end_errors = []
            for traj in trajectories:
                outcome = execute(cell, watch, traj)
                if outcome.status is not Status.SUCCEEDED:
                    print(f"  {flavour}: trajectory {traj.id} {outcome.status.value}: {outcome.reason}")
                    return
                controller.wait_event("servo_stop", after=time.monotonic() - 0.5)
                end_errors.append(float(np.max(np.abs(np.asarray(controller.snapshot()["q"]) - traj.q[-1]))))
            period = 1.0 / controller.rate_hz
            servo = [e.t for e in controller.events("servoj") if e.t >= t0]
            # one stretch of streaming per trajectory: intervals across the servoStop gaps are not periods
            stops = [e.t for e in controller.events("servo_stop") if e.t >= t0]
            stretches, begin = [], 0
            for stop in stops:
                end = next((i for i, t in enumerate(servo) if t > stop), len(servo))
                stretches.append(servo[begin:end])
                begin = end
            intervals = np.concatenate([np.diff(s) for s in stretches if len(s) > 1])
            jitter = np.abs(intervals - period)
            stats = {
                "n": intervals.size,
                "mean_period_s": float(intervals.mean()),
                "jitter_max_s": float(jitter.max()),
                "jitter_p50_s": float(np.percentile(jitter, 50)),
                "jitter_p99_s": float(np.percentile(jitter, 99)),
            }
            track = tracking(controller.samples(t0), LOOKAHEAD_S)
            total = sum(t.duration for t in trajectories)
            print(
                f"{flavour}: {len(trajectories)} trajectories of {RECIPE.name} ({total:.2f} s), {stats['n']} servoJ "
                f"intervals at {controller.rate_hz:.0f} Hz: mean period {stats['mean_period_s'] * 1e3:.3f} ms, "
                f"jitter p50 {stats['jitter_p50_s'] * 1e3:.3f} ms p99 {stats['jitter_p99_s'] * 1e3:.3f} ms "
                f"max {stats['jitter_max_s'] * 1e3:.1f} ms"
            )
            print(
                f"  following error to the servoJ target p99 {track['raw_p99_rad'] * 1e3:.2f} mrad "
                f"(max {track['raw_max_rad'] * 1e3:.2f}); to the target {LOOKAHEAD_S:g} s earlier p99 "
                f"{track['lagged_p99_rad'] * 1e3:.2f} mrad (max {track['lagged_max_rad'] * 1e3:.2f}); "
                f"end error max {max(end_errors) * 1e3:.3f} mrad"
            )
        finally:
            stop_process(process)
            watch.close()
            heartbeat.close()
            cell.close()
            controller.close()


def stops(q0, tmp: Path) -> None:
    from drapecell.core.motion.joint_moves import rest_to_rest
    from drapecell.core.robot import load_robot

    limits = load_robot("ur10").limits.scaled(0.6)
    with Bus.open(BusSettings.loopback()) as bus:
        controller, heartbeat, process, cell, watch = start_cell("e-series", q0, bus, tmp / "driver-stops.log")
        seen: list[tuple[float, CobotState]] = []
        handle = bus.subscribe(
            device_key("sim", "cobot", "arm", "state"), lambda _k, p: seen.append((time.monotonic(), decode(CobotState, p)))
        )
        try:
            arm = cell.cobot("arm")
            traj = rest_to_rest(q0, np.asarray(q0) + [1.0, 0, 0, 0, 0, 0], limits, 0.002)
            runner = threading.Thread(target=arm.execute, args=(traj, Control()))
            runner.start()
            watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.3, what="moving")
            controller.protective_stop("bench")
            sent = controller.wait_event("protective_stop_sent").t
            runner.join(30.0)
            state = watch.wait(lambda s: s.mode == "fault", what="fault")
            t_seen = next(t for t, s in seen if s.seq == state.seq)
            print(
                f"protective stop: on the bus {(t_seen - sent) * 1e3:.1f} ms after the controller sent it "
                f"({(t_seen - sent) * controller.rate_hz:.1f} periods of {1e3 / controller.rate_hz:.0f} ms)"
            )
            for _ in range(60):
                try:
                    arm.reset()
                    break
                except Exception:  # noqa: BLE001 - refused while the controller's unlock delay runs
                    time.sleep(0.1)
            idle = watch.wait(lambda s: s.mode == "idle", what="idle after reset")
            traj = rest_to_rest(np.asarray(idle.q), np.asarray(idle.q) - [1.0, 0, 0, 0, 0, 0], limits, 0.002)
            runner = threading.Thread(target=arm.execute, args=(traj, Control()))
            runner.start()
            watch.wait(lambda s: s.mode == "running" and abs(s.dq[0]) > 0.5, what="moving fast")
            silent = time.monotonic()
            heartbeat.go_silent()
            stop = controller.wait_event("servo_stop", after=silent)
            runner.join(30.0)
            print(
                f"heartbeat loss: servoStop {(stop.t - silent) * 1e3:.0f} ms after the last heartbeat (timeout "
                f"{TEST_SAFETY_TIMEOUT_S * 1e3:.0f} ms + the stop ramp + settling), arm speed then "
                f"{stop.data['dq']:.4f} rad/s"
            )
        finally:
            handle.close()
            stop_process(process)
            watch.close()
            heartbeat.close()
            cell.close()
            controller.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tmp", type=Path, default=Path("/tmp/bench_ur_rtde"))
    args = parser.parse_args()
    args.tmp.mkdir(parents=True, exist_ok=True)
    trajectories, q0 = planned_trajectories()
    for flavour in ("e-series", "cb3"):
        stream(flavour, trajectories, q0, args.tmp)
    stops(q0, args.tmp)


if __name__ == "__main__":
    main()
