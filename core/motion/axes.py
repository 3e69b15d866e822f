"""Timing many axes together: the arm's joints and a grid tool's actuators as one ruckig problem.

A grid-wave drape moves the arm and every actuator of the grid (12 × 10 = 120 strokes) so that
they start and arrive together. Ruckig synchronises any number of DoFs in one offline
``calculate``, so the only thing to add is one limits object over all the axes, in a fixed order.
"""

from __future__ import annotations

import numpy as np

from ..limits import JointLimits


def stack_limits(*groups: JointLimits) -> JointLimits:
    """One limits object over the axes of several groups, in the given order (names must be unique)."""
    names = tuple(name for g in groups for name in g.names)
    if len(set(names)) != len(names):
        seen: set[str] = set()
        repeated = sorted({n for n in names if n in seen or seen.add(n)})
        raise ValueError(f"axis names must be unique across groups; repeated: {', '.join(repeated)}")
    return JointLimits(
        names,
        np.concatenate([g.lower for g in groups]),
        np.concatenate([g.upper for g in groups]),
        np.concatenate([g.max_velocity for g in groups]),
        np.concatenate([g.max_acceleration for g in groups]),
        np.concatenate([g.max_jerk for g in groups]),
    )


def uniform_limits(names: tuple[str, ...], lower: float, upper: float, velocity: float, acceleration: float, jerk: float) -> JointLimits:
    """The same limits for every axis of a group (e.g. identical grid actuators) [m or rad, per s...]."""
    n = len(names)
    return JointLimits(tuple(names), np.full(n, lower), np.full(n, upper), np.full(n, velocity), np.full(n, acceleration), np.full(n, jerk))
