"""The order in which cups touch down: FlexDraper's square and skewed waves (section 9, Fig. 12).

The square wave starts at one cup and spreads outward in square rings; the skewed wave starts
in a corner and moves as a straight front at a constant angle. The paper found the square wave
best for 0/90 plies and the skewed wave for ±45 plies (stretching along the fibre diagonal
wrinkles a ±45 ply under a square wave), so that is the default choice; a recipe may override.
The first contact is chosen from the geometry: the cup whose target is nearest the tool (the
highest point of the mould under the ply, so the ply meets the mould there first anyway).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

STRATEGIES = ("square", "skewed")


def strategy_for(fibre_angle_rad: float) -> str:
    """'square' for fibres near 0/90 to the tool's grid, 'skewed' for fibres near ±45."""
    folded = abs(math.degrees(fibre_angle_rad)) % 90.0
    return "skewed" if 22.5 <= folded <= 67.5 else "square"


@dataclass(frozen=True)
class Wave:
    strategy: str
    first_cup: int  # index into the active cups
    touchdown_s: np.ndarray  # (A,) seconds after the wave starts, per active cup
    front_angle_rad: float | None = None  # skewed: the front's direction in the tool plane


def square_wave(rc: np.ndarray, first: int, ring_period_s: float) -> np.ndarray:
    """Touchdown times of cups at grid (row, col) ``rc`` (A, 2): one square ring per period."""
    ring = np.max(np.abs(rc - rc[first]), axis=1)
    return ring * ring_period_s


def skewed_wave(xy: np.ndarray, first: int, front_angle_rad: float, speed_m_s: float) -> np.ndarray:
    """Touchdown times of cups at tool-plane positions ``xy`` (A, 2): a straight front through the
    first cup along ``front_angle_rad``, moving perpendicular to itself at ``speed_m_s`` into the ply."""
    normal = np.array([-math.sin(front_angle_rad), math.cos(front_angle_rad)])
    distance = (xy - xy[first]) @ normal
    if np.median(distance) < 0:
        distance = -distance
    return np.maximum(distance, 0.0) / speed_m_s


def first_contact(strategy: str, rc: np.ndarray, touch_strokes: np.ndarray) -> int:
    """The cup where the wave starts: the shortest touchdown stroke (the mould is nearest there),
    among the corner cups for the skewed wave; ties go to the lowest index."""
    candidates = np.arange(len(rc))
    if strategy == "skewed":
        r, c = rc[:, 0], rc[:, 1]
        corners = [np.flatnonzero((r == fr(r)) & (c == fc(c))) for fr in (np.min, np.max) for fc in (np.min, np.max)]
        candidates = np.unique(np.concatenate(corners))
    return int(candidates[np.argmin(np.round(touch_strokes[candidates], 6))])


def plan_wave(
    strategy: str,
    rc: np.ndarray,
    xy: np.ndarray,
    touch_strokes: np.ndarray,
    pitch_m: float,
    speed_m_s: float,
    fibre_angle_rad: float,
    front_angle_rad: float | None = None,
) -> Wave:
    """The wave for active cups at grid (row, col) ``rc`` and tool-plane ``xy``; the skewed front
    runs along the fibres by default (so the drape advances across one fibre family at a time)."""
    if strategy not in STRATEGIES:
        raise ValueError(f"unknown wave strategy {strategy!r}; use one of {', '.join(STRATEGIES)}")
    first = first_contact(strategy, rc, touch_strokes)
    if strategy == "square":
        return Wave(strategy, first, square_wave(rc, first, pitch_m / speed_m_s))
    if front_angle_rad is None:  # the fibre family whose line through the corner leaves every cup on one side

        def spill(angle: float) -> float:
            normal = np.array([-math.sin(angle), math.cos(angle)])
            distance = (xy - xy[first]) @ normal
            return float(min(-distance.min(), distance.max()))

        front_angle_rad = min((fibre_angle_rad, fibre_angle_rad + math.pi / 2), key=spill)
    return Wave(strategy, first, skewed_wave(xy, first, front_angle_rad, speed_m_s), front_angle_rad)
