"""Motion planning benchmark: a 1,000-point stroke on the UR10, and a 126-axis synchronised move.

Run: .venv/bin/python bench/bench_motion.py [--repeat N]

Prints the median of N runs for each stage (surface path, IK, timing, validation, the whole plan),
the trajectory's duration beside the time-optimal lower bound from the TCP speed caps alone, and,
for comparison, placo solving one pose per point. Goal: the whole 1,000-point plan under 100 ms.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from drapecell.core.limits import APPROACH_TCP_SPEED_M_S, COLLABORATIVE_TCP_SPEED_M_S
from drapecell.core.motion.axes import stack_limits, uniform_limits
from drapecell.core.motion.ik import IkSolver
from drapecell.core.motion.joint_moves import rest_to_rest
from drapecell.core.motion.path_ik import solve_path_ik
from drapecell.core.motion.path_timing import time_joint_path
from drapecell.core.motion.surface_path import CONTACT, surface_path
from drapecell.core.motion.validate import validate_trajectory
from drapecell.core.robot import RobotModel, robot_urdf

POINTS = 1000
CLEARANCE = 0.05  # [m]


def tool_robot() -> RobotModel:
    T_flange_tcp = np.eye(4)
    T_flange_tcp[:3, 3] = [0.01, 0.0, 0.15]
    return RobotModel("ur10", robot_urdf("ur10"), T_flange_tcp=T_flange_tcp)


def wavy_stroke() -> tuple[np.ndarray, np.ndarray]:
    """A 1 m stroke across the table 0.7 m in front of the base, weaving ±5 cm, surface tilted 10°."""
    y = np.linspace(-0.5, 0.5, 60)
    x = 0.7 + 0.05 * np.sin(2 * np.pi * y / 0.5)
    slope = np.radians(10.0)
    z = np.tan(slope) * (x - 0.7)
    normal = np.array([-np.sin(slope), 0.0, np.cos(slope)])
    return np.stack([x, y, z], axis=1), np.tile(normal, (len(y), 1))


def spacing_for(points: np.ndarray, normals: np.ndarray, count: int) -> float:
    """The spacing that makes the whole path (approach + contact + retract) ``count`` points long."""
    low, high = 1e-4, 0.05
    for _ in range(60):
        mid = 0.5 * (low + high)
        n = surface_path(points, normals, spacing=mid, clearance=CLEARANCE).points
        if n > count:
            low = mid
        else:
            high = mid
    return high


def median_ms(fn, repeat: int):
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = fn()
        times.append((time.perf_counter() - start) * 1000.0)
    return statistics.median(times), result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=7)
    args = parser.parse_args()
    repeat = max(args.repeat, 1)

    robot = tool_robot()
    build_ms, ik = median_ms(lambda: IkSolver(robot), 3)
    points, normals = wavy_stroke()
    spacing = spacing_for(points, normals, POINTS)
    seed = np.array([np.pi, -1.2, 1.8, -2.2, -1.57, 0.0])

    def make_path():
        return surface_path(points, normals, spacing=spacing, clearance=CLEARANCE, tilt_rad=np.radians(15.0))

    path_ms, path = median_ms(make_path, repeat)
    ik_ms, joints = median_ms(lambda: solve_path_ik(robot, path, seed, ik=ik), repeat)
    caps = np.where(path.kind == CONTACT, COLLABORATIVE_TCP_SPEED_M_S, APPROACH_TCP_SPEED_M_S)
    timing_ms, timed = median_ms(lambda: time_joint_path(joints, robot.limits, tcp_speed_limit=caps), repeat)
    traj = timed.trajectory
    interval = np.clip(np.searchsorted(path.s, timed.s, side="right") - 1, 0, path.points - 2)
    sample_caps = np.maximum(caps[interval], caps[interval + 1])

    def validate():
        return validate_trajectory(traj, robot.limits, robot=robot, tcp_speed_limit=sample_caps, reference_path=path.T)

    validate_ms, report = median_ms(validate, repeat)

    def whole_plan():
        p = make_path()
        j = solve_path_ik(robot, p, seed, ik=ik)
        t = time_joint_path(j, robot.limits, tcp_speed_limit=caps)
        return validate_trajectory(t.trajectory, robot.limits, robot=robot, tcp_speed_limit=sample_caps, reference_path=p.T)

    total_ms, _ = median_ms(whole_plan, repeat)

    # placo one solve per point, warm-started from the previous one, on the first 100 points
    def placo_per_point():
        q = seed
        for T in path.T[:100]:
            q = ik.solve(T, q)
        return q

    placo_ms, _ = median_ms(placo_per_point, 3)

    contact = path.kind == CONTACT
    contact_length = float(np.sum(np.diff(path.s)[contact[:-1] & contact[1:]]))
    print(f"path: {path.points} points, {path.length:.3f} m ({contact_length:.3f} m in contact), spacing {spacing * 1000:.2f} mm")
    print(f"  surface path          {path_ms:8.2f} ms")
    print(f"  IK (placo seed + pinocchio Newton) {ik_ms:8.2f} ms   (placo solver build {build_ms:.1f} ms, once per robot+tool)")
    print(f"  timing (ruckig 1-DoF) {timing_ms:8.2f} ms   ({timed.rounds} check-and-adjust rounds, {traj.samples} samples)")
    print(f"  validation            {validate_ms:8.2f} ms   ({'ok' if report.ok else 'FAILED: ' + report.first_failure()})")
    print(f"  whole plan            {total_ms:8.2f} ms   (goal < 100 ms)")
    print(
        f"  for comparison: placo, one warm-started solve per point (to its 1e-5 m / 1e-4 rad tolerance; "
        f"path IK solves to 1e-9): {placo_ms / 100:.3f} ms per point -> {placo_ms * path.points / 100:.0f} ms "
        f"for the path"
    )
    print(
        f"trajectory duration {traj.duration:.3f} s; lower bound from the TCP caps alone "
        f"{timed.lower_bound:.3f} s (contact {COLLABORATIVE_TCP_SPEED_M_S} m/s, approach/retract "
        f"{APPROACH_TCP_SPEED_M_S} m/s) = {traj.duration / timed.lower_bound:.2f}x; "
        f"contact length / contact cap alone {contact_length / COLLABORATIVE_TCP_SPEED_M_S:.3f} s"
    )
    for check in report.checks:
        print(f"    {check.text()}")

    # 126 synchronised axes: the arm plus a 12 × 10 grid of actuators
    grid = uniform_limits(tuple(f"cup_{r}_{c}" for r in range(12) for c in range(10)), 0.0, 0.1, 0.05, 0.5, 5.0)
    limits = stack_limits(robot.limits, grid)
    rng = np.random.default_rng(0)
    start = np.concatenate([seed, rng.uniform(0.0, 0.1, 120)])
    goal = np.concatenate([seed + rng.uniform(-0.5, 0.5, 6), rng.uniform(0.0, 0.1, 120)])
    move_ms, move = median_ms(lambda: rest_to_rest(start, goal, limits, 0.002), repeat)

    from ruckig import InputParameter, Ruckig
    from ruckig import Trajectory as RuckigTrajectory

    otg, inp, profile = Ruckig(126), InputParameter(126), RuckigTrajectory(126)
    inp.current_position, inp.target_position = start.tolist(), goal.tolist()
    inp.max_velocity = limits.max_velocity.tolist()
    inp.max_acceleration = limits.max_acceleration.tolist()
    inp.max_jerk = limits.max_jerk.tolist()
    calc_ms, _ = median_ms(lambda: otg.calculate(inp, profile), repeat)
    move_ok = validate_trajectory(move, limits).ok
    print(
        f"126-axis synchronised move: ruckig calculate {calc_ms:.3f} ms; with sampling at 500 Hz "
        f"{move_ms:.2f} ms ({move.samples} samples, {move.duration:.2f} s, {'valid' if move_ok else 'INVALID'})"
    )


if __name__ == "__main__":
    main()
