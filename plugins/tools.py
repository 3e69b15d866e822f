"""The built-in draping tools: RWTH's squeegee, silicone roller, silicone stamp and combined tool,
and FlexDraper's suction-cup grid.

Sizes are chosen like the papers' tools (the RWTH paper gives no dimensions; these are
plausible hand-tool sizes); a cell with other tools registers its own specs the same way.
"""

from __future__ import annotations

import math

import numpy as np

from drapecell.api import CombinedToolSpec, RollerSpec, SqueegeeSpec, StampSpec, SuctionGridSpec, ToolLimits, hookimpl, tcp_offset

# pressing hard enough to consolidate a prepreg ply, well below the 140 N hand limit
CONTACT_LIMITS = ToolLimits(max_speed_m_s=0.15, max_force_n=60.0, min_force_n=10.0)
STAMP_LIMITS = ToolLimits(max_speed_m_s=0.10, max_force_n=100.0, min_force_n=20.0)


def squeegee() -> SqueegeeSpec:
    return SqueegeeSpec(
        "squeegee", blade_width_m=0.04, blade_thickness_m=0.004, tip_radius_m=0.001, tcp_from_flange=tcp_offset(0.16), limits=CONTACT_LIMITS
    )


def roller() -> RollerSpec:
    return RollerSpec("roller", radius_m=0.008, width_m=0.03, tcp_from_flange=tcp_offset(0.15), limits=CONTACT_LIMITS)


def stamp() -> StampSpec:
    return StampSpec("stamp", length_m=0.10, width_m=0.07, rolloff_radius_m=0.10, tcp_from_flange=tcp_offset(0.14), limits=STAMP_LIMITS)


FACE_TURN_RAD = math.radians(60.0)  # the combined tool's squeegee and roller faces, turned from the stamp's


def turned(T_tcp: np.ndarray, angle_rad: float) -> np.ndarray:
    """``T_tcp`` (a face's TCP in the flange frame) turned by ``angle_rad`` about the flange's y axis."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    R = np.eye(4)
    R[0, 0], R[0, 2], R[2, 0], R[2, 2] = c, s, -s, c
    return R @ T_tcp


def combined() -> CombinedToolSpec:
    """Three faces on one body, pointing apart: the stamp along the flange axis, the squeegee and the
    roller turned 60° to either side of it about the flange's y axis (a three-sided head like RWTH's).

    With all faces along the flange axis the squeegee and roller stood 20 and 10 mm proud of the
    stamp and entered a flat area whenever the stamp pressed it; turned apart, the face at work is
    the lowest point of the head and the others stand well clear of the surface it works on.
    """
    return CombinedToolSpec(
        "combined",
        faces=(
            SqueegeeSpec(
                "combined.squeegee", 0.03, 0.004, 0.001, tcp_from_flange=turned(tcp_offset(0.17), FACE_TURN_RAD), limits=CONTACT_LIMITS
            ),
            RollerSpec("combined.roller", 0.008, 0.025, tcp_from_flange=turned(tcp_offset(0.16), -FACE_TURN_RAD), limits=CONTACT_LIMITS),
            StampSpec("combined.stamp", 0.06, 0.05, 0.10, tcp_from_flange=tcp_offset(0.15), limits=STAMP_LIMITS),
        ),
    )


def suction_grid() -> SuctionGridSpec:
    return SuctionGridSpec("suction_grid")  # 12 × 10 cups, 110 mm pitch, 150 mm stroke


@hookimpl
def drapecell_register_tools() -> list:
    return [squeegee(), roller(), stamp(), combined(), suction_grid()]
