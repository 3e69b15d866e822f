"""Ply materials as far as tool choice needs them.

A woven fabric drapes by shearing its crossovers until neighbouring yarns jam: the locking
angle. A surface that asks for more shear than that wrinkles, whatever tool drapes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """A fabric: its name and locking (jamming) shear angle [rad]."""

    name: str = "woven prepreg (4-harness satin)"
    locking_angle_rad: float = math.radians(45.0)  # typical woven fabrics lock between 40° and 60°

    def __post_init__(self) -> None:
        if not 0 < self.locking_angle_rad < math.pi / 2:
            raise ValueError(f"locking angle must be in (0, 90°), got {math.degrees(self.locking_angle_rad):.1f}°")

    @classmethod
    def from_deg(cls, name: str, locking_angle_deg: float) -> "Material":
        return cls(name, math.radians(locking_angle_deg))
