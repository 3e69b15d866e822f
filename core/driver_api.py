"""What a driver backend plugin offers: a device kind, a backend name and a factory.

A backend is the device-specific half of a driver (the sim arm, a UR over RTDE); the protocol
half (commands, checks, state streams, fail-safe stops) is shared, so every backend of a kind
behaves the same on the wire.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class DriverOptions:
    """What `drapecell driver` passes to a backend besides the bus; a backend uses what applies."""

    cell: str
    name: str
    robot: str = "ur10"
    initial_joints: list[float] | None = None  # [rad]
    safety_timeout_s: float | None = None
    rows: int | None = None  # grid tools: cups along y (None: the backend's default)
    cols: int | None = None  # grid tools: cups along x
    sim_speed: int = 1  # sim backends: simulated seconds per wall-clock second (control ticks per cycle)


@dataclass(frozen=True)
class DriverBackend:
    """``serve(bus, options, stop_event)`` runs the driver until ``stop_event`` is set, then stops
    the device safely and returns; it raises DrapecellError for bad options."""

    kind: str  # cobot | grid | camera
    backend: str  # sim | ...
    serve: Callable[[Any, DriverOptions, Any], None]
    description: str = ""

    @property
    def name(self) -> str:
        return f"{self.kind}/{self.backend}"
