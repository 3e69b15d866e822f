"""The spatula's specification: a narrow blade with a rounded tip, pressed edge-on into a corner."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from drapecell.api import (
    COLLABORATIVE_MAX_FORCE_N,
    COLLABORATIVE_TCP_SPEED_M_S,
    ToolGeometry,
    ToolLimits,
    blade_stiffness,
    squeegee_geometry,
    tcp_offset,
)


@dataclass(frozen=True)
class SpatulaSpec:
    """A blade ``blade_width_m`` wide (along the TCP's y), ``blade_thickness_m`` thick (along x) with a
    tip rounded to ``tip_radius_m``; the TCP sits at the tip's lowest point [m]. Drawn along a corner
    edge-on (its width along the corner line) it presses the ply into both walls at once."""

    name: str
    blade_width_m: float
    blade_thickness_m: float
    tip_radius_m: float
    tcp_from_flange: np.ndarray = field(compare=False)
    limits: ToolLimits
    kind: str = "spatula"
    contact: bool = True

    def __post_init__(self) -> None:
        for key in ("blade_width_m", "blade_thickness_m", "tip_radius_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"tool {self.name!r}: {key} must be positive")
        if self.limits.max_speed_m_s > COLLABORATIVE_TCP_SPEED_M_S or self.limits.max_force_n > COLLABORATIVE_MAX_FORCE_N:
            raise ValueError(f"tool {self.name!r}: limits above the collaborative caps for contact tools")

    @property
    def working_width_m(self) -> float:
        return self.blade_width_m

    def surface_samples(self) -> ToolGeometry:
        # the blade is sampled like any blade: tip, flanks (their lowest millimetres work) and holder
        return squeegee_geometry(self)

    def area_stiffness_n_m3(self) -> float:
        # a stiff nylon blade on the ply stack, like a squeegee's working edge [N/m³]
        return blade_stiffness()


def spatula() -> SpatulaSpec:
    """A 12 mm wide, 2 mm thick blade with a 1 mm tip radius, 0.16 m out from the flange."""
    return SpatulaSpec(
        "spatula",
        blade_width_m=0.012,
        blade_thickness_m=0.002,
        tip_radius_m=0.001,
        tcp_from_flange=tcp_offset(0.16),
        limits=ToolLimits(max_speed_m_s=0.1, max_force_n=40.0, min_force_n=5.0),
    )
