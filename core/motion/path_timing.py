"""Timing a joint path: a jerk-limited profile of the path parameter (step 3 of the motion pipeline, docs/architecture.md).

The tool stays exactly on the geometric path because only the path parameter s (TCP arc length)
is timed; the joints follow q(s), a C2 cubic spline through the IK solutions of each segment.
With ṡ, s̈, s⃛ the joint derivatives are, per joint,

    dq = q'ṡ,   ddq = q''ṡ² + q's̈,   dddq = q'''ṡ³ + 3q''ṡs̈ + q's⃛,

so bounds on ṡ, s̈, s⃛ that keep every term inside its share of the joint limits follow from
max |q'|, |q''|, |q'''| (numpy over the whole path at once). The path is cut into zones where
those bounds are about equal; the profile is ruckig state-to-state in one degree of freedom from
zone boundary to zone boundary (zero s̈ there, boundary speeds chosen by a forward-backward pass
so every zone can reach them), and it comes to rest at each of the path's corners (``stops``).
Ruckig's ``intermediate_positions`` (a cloud service) is never used.

The sampled trajectory is then checked against the joint limits and the TCP speed cap; zones
where any limit is exceeded are slowed (time scaling: velocity × f, acceleration × f², jerk × f³)
and the profile is recomputed until every sample holds. Because the split of each limit between
the terms above is conservative, zones left far below every joint limit are then sped up the same
way (never past the TCP cap) for a few rounds, and the fastest timing that held is returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import InputParameter, Result, Ruckig, RuckigError
from ruckig import Trajectory as RuckigTrajectory
from scipy.interpolate import make_interp_spline

from ..errors import PlanningError
from ..limits import COBOT_CONTROL_RATE_HZ, JointLimits
from .path_ik import JointPath
from .ruckig_sampling import sample_ruckig
from .trajectory import Trajectory

DEFAULT_DT = 1.0 / COBOT_CONTROL_RATE_HZ  # [s] the driver's control period
TCP_SPEED_MARGIN = 0.995  # ṡ is the reference TCP speed; the spline's TCP differs by round-off
SLACK = 1.0 + 1e-9  # ratios to a limit up to this count as within it


@dataclass
class TimingSettings:
    zone_ratio: float = 0.8  # speed bounds inside one zone stay within this ratio of each other
    min_zone_intervals: int = 8  # a zone spans at least this many path intervals
    reach_margin: float = 0.9  # boundary speeds must be reachable within this fraction of a zone
    max_rounds: int = 12  # check-and-adjust rounds (sample, then slow or speed up zones)
    slowdown_margin: float = 0.97  # an adjusted zone aims this much below the exact factor
    speedup_below: float = 0.9  # zones whose worst joint ratio is below this are sped up
    max_speedup: float = 2.0  # largest time-scaling factor per round


@dataclass
class TimedPath:
    """The sampled trajectory and what the timing knows about it."""

    trajectory: Trajectory
    s: np.ndarray  # K path parameter at each sample [m] (arc length along the whole path)
    s_dot: np.ndarray  # K path speed [m/s]
    lower_bound: float  # [s] path length over the TCP speed cap alone: no timing can be faster
    rounds: int  # check-and-adjust rounds used


@dataclass
class _Segment:
    """A stretch between two stops: the joint spline and its derivatives' maxima per interval."""

    s0: float
    s: np.ndarray  # local arc length at the knots
    spline: object
    d1: np.ndarray  # intervals × dof, max |q'|
    d2: np.ndarray
    d3: np.ndarray
    tcp_cap: np.ndarray  # intervals


@dataclass
class _Zone:
    segment: int
    s_start: float  # local to the segment
    length: float
    v: float
    a: float
    j: float
    d1: np.ndarray
    d2: np.ndarray
    d3: np.ndarray
    tcp_cap: float
    v_hard: float  # ṡ above this breaks the TCP cap or a joint velocity limit outright


def _segments(path: JointPath, tcp_cap: np.ndarray) -> list[_Segment]:
    segments = []
    for a, b in zip(path.stops[:-1], path.stops[1:]):
        if b <= a:
            continue
        s = path.s[a : b + 1] - path.s[a]
        if np.any(np.diff(s) <= 0.0):
            i = a + int(np.flatnonzero(np.diff(s) <= 0.0)[0]) + 1
            raise PlanningError("the path parameter does not increase (repeated point)", index=int(i))
        spline = make_interp_spline(s, path.q[a : b + 1], k=min(3, len(s) - 1))
        # derivatives at knots and interval midpoints: q'' is linear and q''' constant per interval,
        # so these catch their maxima exactly and q' (quadratic) to within round-off of the spacing
        mid = 0.5 * (s[:-1] + s[1:])
        derivative = [spline.derivative(n) if n <= spline.k else None for n in (1, 2, 3)]
        maxima = []
        for d in derivative:
            if d is None:
                maxima.append(np.zeros((len(s) - 1, path.q.shape[1])))
                continue
            at_knots = np.abs(d(s))
            maxima.append(np.maximum(np.maximum(at_knots[:-1], at_knots[1:]), np.abs(d(mid))))
        cap = np.minimum(tcp_cap[a:b], tcp_cap[a + 1 : b + 1])
        segments.append(_Segment(float(path.s[a]), s, spline, *maxima, cap))
    if not segments:
        raise PlanningError("a path to time needs at least two distinct points")
    return segments


def _zones(seg_index: int, seg: _Segment, limits: JointLimits, settings: TimingSettings) -> list[_Zone]:
    vmax, amax, jmax = limits.max_velocity, limits.max_acceleration, limits.max_jerk
    tiny = 1e-12
    v_hard = np.minimum(seg.tcp_cap * TCP_SPEED_MARGIN, np.min(vmax / np.maximum(seg.d1, tiny), axis=1))
    v_interval = np.minimum.reduce(
        [
            v_hard,
            np.min(np.sqrt(0.5 * amax / np.maximum(seg.d2, tiny)), axis=1),
            np.min(np.cbrt(jmax / (3.0 * np.maximum(seg.d3, tiny))), axis=1),
        ]
    )
    n = len(v_interval)
    zones = []
    start = 0
    while start < n:
        stop = min(start + settings.min_zone_intervals, n)
        low, high = v_interval[start:stop].min(), v_interval[start:stop].max()
        while stop < n and min(low, v_interval[stop]) >= settings.zone_ratio * max(high, v_interval[stop]):
            low, high = min(low, v_interval[stop]), max(high, v_interval[stop])
            stop += 1
        if n - stop < settings.min_zone_intervals:
            stop = n
        d1, d2, d3 = (np.max(d[start:stop], axis=0) for d in (seg.d1, seg.d2, seg.d3))
        v = float(v_interval[start:stop].min())
        a = float(np.min(np.minimum(0.5 * amax / np.maximum(d1, tiny), jmax / (9.0 * v * np.maximum(d2, tiny)))))
        j = float(np.min(jmax / (3.0 * np.maximum(d1, tiny))))
        zones.append(
            _Zone(
                seg_index,
                float(seg.s[start]),
                float(seg.s[stop] - seg.s[start]),
                v,
                a,
                j,
                d1,
                d2,
                d3,
                float(seg.tcp_cap[start:stop].min()),
                float(v_hard[start:stop].min()),
            )
        )
        start = stop
    return zones


def _change_distance(v0: float, v1: float, a: float, j: float) -> float:
    """Distance a jerk-limited change from v0 to v1 (zero acceleration at both ends) needs."""
    dv = abs(v1 - v0)
    duration = 2.0 * np.sqrt(dv / j) if dv <= a * a / j else dv / a + a / j
    return 0.5 * (v0 + v1) * duration


def _reach(v0: float, v_cap: float, length: float, a: float, j: float) -> float:
    """The highest speed ≤ v_cap reachable from v0 within ``length`` (bisection: monotone)."""
    if _change_distance(v0, v_cap, a, j) <= length:
        return v_cap
    low, high = v0, v_cap
    for _ in range(40):
        mid = 0.5 * (low + high)
        if _change_distance(v0, mid, a, j) <= length:
            low = mid
        else:
            high = mid
    return low


def _boundary_speeds(zones: list[_Zone], margin: float) -> np.ndarray:
    """Path speed at each zone boundary: 0 at stops, within both neighbours' caps, reachable."""
    v = np.zeros(len(zones) + 1)
    for k in range(1, len(zones)):
        same_segment = zones[k - 1].segment == zones[k].segment
        v[k] = min(zones[k - 1].v, zones[k].v) if same_segment else 0.0
    for k, z in enumerate(zones):  # forward: accelerate no faster than the zone allows
        v[k + 1] = min(v[k + 1], _reach(v[k], v[k + 1], margin * z.length, z.a, z.j))
    for k in range(len(zones) - 1, -1, -1):  # backward: brake in time
        z = zones[k]
        v[k] = min(v[k], _reach(v[k + 1], v[k], margin * z.length, z.a, z.j))
    return v


def _profiles(zones: list[_Zone], v: np.ndarray) -> list[RuckigTrajectory]:
    otg = Ruckig(1)
    inp = InputParameter(1)
    profiles = []
    for k, z in enumerate(zones):
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [float(v[k])], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [z.length], [float(v[k + 1])], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [z.v], [z.a], [z.j]
        inp.min_velocity = [0.0]  # s never runs backwards
        profile = RuckigTrajectory(1)
        try:
            result = otg.calculate(inp, profile)
        except RuckigError as error:
            raise PlanningError(f"ruckig could not time path zone {k} ({z.length:.4f} m)") from error
        if result not in (Result.Working, Result.Finished):
            raise PlanningError(f"ruckig could not time path zone {k} ({result})")
        profiles.append(profile)
    return profiles


def _sample(segments, zones, profiles, dt):
    durations = np.array([pr.duration for pr in profiles])
    starts = np.concatenate([[0.0], np.cumsum(durations)])
    total = float(starts[-1])
    count = max(int(np.ceil(total / dt - 1e-9)), 0) + 1
    t = np.minimum(np.arange(count) * dt, total)
    zone_of = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(zones) - 1)
    s = np.empty(count)
    sd = np.empty(count)
    sdd = np.empty(count)
    for k, (z, pr) in enumerate(zip(zones, profiles)):
        idx = np.flatnonzero(zone_of == k)
        if idx.size:
            pos, vel, acc = sample_ruckig(pr, np.minimum(t[idx] - starts[k], pr.duration))
            s[idx], sd[idx], sdd[idx] = z.s_start + pos[:, 0], vel[:, 0], acc[:, 0]
    seg_of = np.array([z.segment for z in zones])[zone_of]
    dof = segments[0].d1.shape[1]
    q, dq, ddq = np.empty((count, dof)), np.empty((count, dof)), np.empty((count, dof))
    for g, seg in enumerate(segments):
        idx = np.flatnonzero(seg_of == g)
        if not idx.size:
            continue
        local = np.clip(s[idx], 0.0, seg.s[-1])
        q[idx] = seg.spline(local)
        d1 = seg.spline(local, 1)
        d2 = seg.spline(local, 2) if seg.spline.k >= 2 else np.zeros_like(d1)
        dq[idx] = d1 * sd[idx, None]
        ddq[idx] = d2 * (sd[idx, None] ** 2) + d1 * sdd[idx, None]
        s[idx] = local + seg.s0
    dq[-1] = 0.0
    ddq[-1] = 0.0
    return q, dq, ddq, s, sd, zone_of


def time_joint_path(
    path: JointPath,
    limits: JointLimits,
    *,
    tcp_speed_limit: float | np.ndarray,
    dt: float = DEFAULT_DT,
    settings: TimingSettings | None = None,
) -> TimedPath:
    """A jerk-limited trajectory along ``path`` that holds every joint limit and the TCP speed cap.

    Args:
        path: joint positions along a tool path; ``path.s`` must be the TCP arc length [m].
        limits: joint limits (velocity, acceleration, jerk are used; positions were checked by IK).
        tcp_speed_limit: TCP speed cap [m/s], one number or one per path point (e.g. slower on approach).
        dt: sample period [s].

    Raises:
        PlanningError: when ruckig cannot time a zone or the limits still fail after slowing down.
    """
    settings = settings or TimingSettings()
    cap = np.broadcast_to(np.asarray(tcp_speed_limit, dtype=float), path.s.shape).copy()
    if np.any(~np.isfinite(cap)) or np.any(cap <= 0.0):
        raise PlanningError("the TCP speed limit must be positive and finite")
    segments = _segments(path, cap)
    zones = [z for g, seg in enumerate(segments) for z in _zones(g, seg, limits, settings)]
    lower_bound = float(sum(np.sum(np.diff(seg.s) / seg.tcp_cap) for seg in segments))
    best = None
    rounds = 0
    for rounds in range(1, settings.max_rounds + 1):
        v = _boundary_speeds(zones, settings.reach_margin)
        profiles = _profiles(zones, v)
        sampled = _sample(segments, zones, profiles, dt)
        joint_ratio, tcp_ratio = _zone_ratios(sampled, zones, limits, dt)
        ratio = np.maximum(joint_ratio, tcp_ratio)
        feasible = bool(np.all(ratio <= SLACK))
        duration = (len(sampled[0]) - 1) * dt
        if feasible and (best is None or duration < best[0]):
            best = (duration, sampled)
        # slow the zones over a limit; once feasible, speed up the ones far below every joint limit
        grow = feasible and best is not None and duration <= best[0]
        changed = False
        for k, z in enumerate(zones):
            if ratio[k] > SLACK:
                _scale(z, settings.slowdown_margin / ratio[k])
                changed = True
            elif grow and joint_ratio[k] < settings.speedup_below:
                _scale(z, min(settings.max_speedup, settings.slowdown_margin / max(joint_ratio[k], 1e-9)))
                changed = True
        if not changed or (feasible and not grow):
            break
    if best is None:
        raise PlanningError(
            f"the path could not be timed within the joint limits after {rounds} rounds "
            f"(zone {int(np.argmax(ratio))} still at {float(np.max(ratio)):.3f} of its limit)"
        )
    q, dq, ddq, s, sd, _ = best[1]
    trajectory = Trajectory(tuple(path.joint_names), dt, q, dq, ddq, limits)
    return TimedPath(trajectory, s, sd, lower_bound, rounds)


def _scale(z: _Zone, f: float) -> None:
    """Time scaling of one zone by ``f``: speed × f, acceleration × f², jerk × f³ (speed within its hard cap)."""
    z.v = min(z.v * f, z.v_hard)
    z.a *= f * f
    z.j *= f * f * f


def _zone_ratios(sampled, zones, limits: JointLimits, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Per zone, the worst joint-limit ratio in time-scaling units (v, √a, ∛j) and the TCP ratio."""
    _, dq, ddq, _, sd, zone_of = sampled
    joint = np.maximum(
        np.max(np.abs(dq) / limits.max_velocity, axis=1),
        np.sqrt(np.max(np.abs(ddq) / limits.max_acceleration, axis=1)),
    )
    jerk = np.cbrt(np.max(np.abs(np.diff(ddq, axis=0)) / dt / limits.max_jerk, axis=1))
    joint[1:] = np.maximum(joint[1:], jerk)
    joint[:-1] = np.maximum(joint[:-1], jerk)
    tcp = sd / np.array([z.tcp_cap for z in zones])[zone_of]
    joint_zone = np.zeros(len(zones))
    tcp_zone = np.zeros(len(zones))
    np.maximum.at(joint_zone, zone_of, joint)
    np.maximum.at(tcp_zone, zone_of, tcp)
    return joint_zone, tcp_zone
