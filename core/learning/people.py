"""Laminators as people: habits that stay with a person across their recordings.

Every person who demonstrates has a profile drawn once from a seed: how fast they usually stroke
and how much that varies between their strokes, how hard they press (how far the tool goes into
the ply; the demonstrations are kinematic, so pressure is this depth, not a force), how far they
lean the tool, their tremor, which way and in which order they work a feature (from which end of
an edge; an area's raster at their own angle, lane by lane from one side or from the middle
outwards), how often and how long they pause mid-stroke, and whether they hesitate at first
contact (a short push forward and back, then the stroke). One recording's :class:`~.demos.Style` is
drawn from the profile: the person's habit with their own stroke-to-stroke spread.

:func:`stroke_progress` turns a style into the distance along the stroke path over time: a
minimum-jerk stroke, held still during each pause, after the hesitation if there is one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LANE_ORDERS = ("side", "centre-out")  # an area's raster from one side, or from the middle outwards
HESITATION_S = 0.4  # a hesitant start: forward and back along the path in this long [s] ...
HESITATION_SHARE = 0.3  # ... or in this share of a shorter stroke


@dataclass(frozen=True)
class Person:
    """One laminator's habits (SI units; drawn by :meth:`draw`)."""

    id: int
    speed_m_s: float  # their usual mean stroke speed while moving
    speed_spread: float  # their stroke-to-stroke spread of it (σ of its logarithm)
    press_m: float  # how far they push the tool into the ply, their usual
    tilt_rad: float  # how far they lean the tool against the stroke
    tremor_m: float  # 8–12 Hz physiological tremor amplitude
    wander_m: float  # slow drift of the hand
    reverse_share: float  # how often they work an edge from its other end
    lane_order: str  # one of LANE_ORDERS
    raster_angle_rad: float  # the direction of their area raster in the mould's plan [rad]
    pause_rate_hz: float  # pauses per second of stroking, expected
    pause_s: float  # a pause's usual length
    hesitation_share: float  # how often they hesitate at first contact
    hesitation_m: float  # how far forward a hesitation goes before coming back
    approach_s: float  # their descent onto the mould
    retract_s: float  # their lift away

    @classmethod
    def draw(cls, person_id: int, rng: np.random.Generator) -> "Person":
        """A person from ``rng``: the ranges span careful to brisk laminators."""
        return cls(
            id=int(person_id),
            speed_m_s=float(rng.uniform(0.05, 0.15)),
            speed_spread=float(rng.uniform(0.03, 0.12)),
            press_m=float(rng.uniform(0.0003, 0.003)),
            tilt_rad=float(np.radians(rng.uniform(5.0, 25.0))),
            tremor_m=float(rng.uniform(0.0003, 0.001)),
            wander_m=float(rng.uniform(0.001, 0.003)),
            reverse_share=float(rng.uniform(0.05, 0.95)),
            lane_order=LANE_ORDERS[int(rng.integers(len(LANE_ORDERS)))],
            raster_angle_rad=float(rng.uniform(0.0, np.pi)),
            pause_rate_hz=float(rng.uniform(0.0, 1.2)),
            pause_s=float(rng.uniform(0.1, 0.35)),
            hesitation_share=float(rng.uniform(0.0, 0.8)),
            hesitation_m=float(rng.uniform(0.003, 0.01)),
            approach_s=float(rng.uniform(0.4, 0.8)),
            retract_s=float(rng.uniform(0.3, 0.6)),
        )


@dataclass(frozen=True)
class Pause:
    at: float  # where along the stroke's moving time it starts, as a fraction 0..1
    seconds: float


def draw_pauses(person: Person, moving_s: float, rng: np.random.Generator) -> tuple[Pause, ...]:
    """The pauses of one stroke: a Poisson count at the person's rate, each of about their length,
    placed in the stroke's middle 70 % (nobody pauses in the first or last instant of a stroke)."""
    count = int(rng.poisson(person.pause_rate_hz * moving_s))
    at = np.sort(rng.uniform(0.15, 0.85, count))
    seconds = person.pause_s * rng.uniform(0.6, 1.4, count)
    return tuple(Pause(float(a), float(s)) for a, s in zip(at, seconds))


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile 0 → 1 over τ in 0..1 (a hand's point-to-point reach)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau * tau)


def hesitation_seconds(stroke_s: float) -> float:
    """How long a hesitation takes in a stroke of ``stroke_s`` [s]."""
    return min(HESITATION_S, HESITATION_SHARE * stroke_s)


def stroke_progress(
    t: np.ndarray, stroke_s: float, length_m: float, hesitation_m: float, hesitation_s: float, pauses: tuple[Pause, ...]
) -> np.ndarray:
    """Distance along the stroke path [m] at times ``t`` [s] since first contact.

    The stroke takes ``stroke_s`` in all: a hesitation first (``hesitation_s`` > 0: forward
    ``hesitation_m`` and back in that time), then a minimum-jerk run over ``length_m`` whose clock
    stops for each pause. Without hesitation and pauses it is the plain minimum-jerk stroke.
    """
    t = np.asarray(t, dtype=float)
    lead = hesitation_s
    paused = sum(p.seconds for p in pauses)
    moving_s = stroke_s - lead - paused
    if moving_s <= 0:
        raise ValueError(f"a stroke of {stroke_s:.2f} s has no time to move after {lead:.2f} s hesitating and {paused:.2f} s of pauses")
    clock = t - lead  # the moving clock: wall time less the hesitation and the pauses already begun
    for p in pauses:
        start = p.at * moving_s
        clock = np.where(clock > start, np.maximum(clock - p.seconds, start), clock)
    s = length_m * min_jerk(clock / moving_s)
    if lead:
        before = t < lead
        s = np.where(before, hesitation_m * np.sin(np.pi * np.clip(t, 0.0, lead) / lead) ** 2, s)
    return s
