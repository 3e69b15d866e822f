"""Speed and separation monitoring after ISO/TS 15066, as pure functions.

The protective separation distance for a robot moving at TCP speed v_r towards a person is
    S_p = S_h + S_r + S_s + C + Z_d + Z_r,
    S_h = v_h · (T_r + T_s)   the person walking on while the system reacts and the robot stops,
    S_r = v_r · T_r           the robot moving on while the system reacts,
    S_s = v_r · T_s / 2       the robot's stopping distance (a linear speed ramp over T_s),
C the intrusion distance, Z_d and Z_r the sensor's and the robot's position uncertainties.
Solving S_p(v) ≤ d for v gives the highest robot speed allowed at separation d; the speed scale
is that speed over the nominal one. Every parameter can only be made more conservative than the
defaults (the floors), never less.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from ..limits import FREE_MOVE_TCP_SPEED_M_S, HUMAN_SPEED_M_S, STOP_TIME_S


@dataclass(frozen=True)
class SsmParams:
    """[m, s, m/s]. Defaults are the floors a recipe may raise but not lower (except the last two)."""

    human_speed_m_s: float = HUMAN_SPEED_M_S  # v_h (ISO 13855 walking speed)
    reaction_time_s: float = 0.1  # T_r: detection + monitor + bus + driver latency, conservative
    stopping_time_s: float = STOP_TIME_S  # T_s: every driver's path-following stop from full speed
    intrusion_distance_m: float = 0.2  # C: reach of a hand/arm beyond the detected body points
    sensor_uncertainty_m: float = 0.05  # Z_d
    robot_uncertainty_m: float = 0.02  # Z_r
    reduced_zone_margin_m: float = 1.0  # how far beyond S_p at nominal speed the robot starts to slow
    nominal_tcp_speed_m_s: float = FREE_MOVE_TCP_SPEED_M_S  # the speed a speed scale of 1 stands for

    def __post_init__(self) -> None:
        for f in fields(self):
            if not getattr(self, f.name) >= 0.0:
                raise ValueError(f"SSM {f.name} must be non-negative, got {getattr(self, f.name)}")
        if self.nominal_tcp_speed_m_s <= 0:
            raise ValueError("SSM nominal_tcp_speed_m_s must be positive")


FLOORS = SsmParams()
FLOORED = (
    "human_speed_m_s",
    "reaction_time_s",
    "stopping_time_s",
    "intrusion_distance_m",
    "sensor_uncertainty_m",
    "robot_uncertainty_m",
    "reduced_zone_margin_m",
)


def tuned(**overrides: float) -> SsmParams:
    """Defaults with a recipe's overrides, refusing any that would be less conservative."""
    for name, value in overrides.items():
        if name in FLOORED and value < getattr(FLOORS, name):
            raise ValueError(f"safety.{name} = {value} is below its floor {getattr(FLOORS, name)}")
    return SsmParams(**{**FLOORS.__dict__, **overrides})


def constant_part(p: SsmParams) -> float:
    """S_h + C + Z_d + Z_r: the part of S_p that does not depend on the robot's speed [m]."""
    return (
        p.human_speed_m_s * (p.reaction_time_s + p.stopping_time_s)
        + p.intrusion_distance_m
        + p.sensor_uncertainty_m
        + p.robot_uncertainty_m
    )


def separation_required(p: SsmParams, robot_speed_m_s: float) -> float:
    """S_p for a robot moving at ``robot_speed_m_s`` [m]."""
    return constant_part(p) + robot_speed_m_s * (p.reaction_time_s + 0.5 * p.stopping_time_s)


def allowed_speed(p: SsmParams, distance_m: float) -> float:
    """The highest robot TCP speed with S_p(v) ≤ distance (≤ 0: no motion allowed) [m/s]."""
    return (distance_m - constant_part(p)) / (p.reaction_time_s + 0.5 * p.stopping_time_s)


@dataclass(frozen=True)
class Verdict:
    zone: str  # clear | reduced | protective
    speed_scale: float
    stop: bool
    separation_required_m: float
    reason: str


def judge(p: SsmParams, distance_m: float | None, robot_speed_m_s: float) -> Verdict:
    """Zone, speed scale and stop for the nearest person at ``distance_m`` (None: nobody seen)."""
    required = separation_required(p, robot_speed_m_s)
    if distance_m is None:
        return Verdict("clear", 1.0, False, required, "nobody in the cell")
    clear_beyond = separation_required(p, p.nominal_tcp_speed_m_s) + p.reduced_zone_margin_m
    if distance_m >= clear_beyond:
        return Verdict("clear", 1.0, False, required, f"nearest person {distance_m:.2f} m away")
    v = allowed_speed(p, distance_m)
    if v <= 0.0 or v < robot_speed_m_s:  # closer than S_p at the speed the robot has now
        return Verdict(
            "protective", 0.0, True, required, f"person at {distance_m:.2f} m, inside the protective separation {required:.2f} m"
        )
    # reduced zone: slow linearly from full speed at the clear boundary to the SSM limit near S_p
    ramp = (distance_m - separation_required(p, 0.0)) / (clear_beyond - separation_required(p, 0.0))
    scale = max(0.0, min(1.0, v / p.nominal_tcp_speed_m_s, ramp))
    return Verdict("reduced", scale, False, required, f"person at {distance_m:.2f} m: speed limited to {scale:.2f}")
