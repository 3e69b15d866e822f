"""Which tool the expert takes for a region: the ground truth of tool choice.

The motion demonstrations (``demos.EXPERT_TOOL``) give each feature kind one tool — squeegee on
outside edges, roller on inside edges, stamp on areas. That is a pure function of feature kind,
and the geometric rules (``plugins/selector_rules.py``) encode nearly the same map, so scoring
tool choice against it would be trivial. A laminator chooses by what they see and feel under
the tool, not by the name of the feature, so the tool-choice demonstrations use this model of
their preferences instead. It is a separate function: ``build_dataset`` and the motion recordings
are unchanged (the shipped flow predictor was trained and is re-tested on those).

The preferences, each a habit of hand lamination that the feature-level rules do not encode:

* **outside edges**: the squeegee (the blade pulls the ply round the edge).
* **inside edges**: the roller when its radius fits the fillet; in a fillet tighter than the
  roller, the squeegee's tip pushes the ply into the corner (the rules send such an edge to the
  human instead).
* **steep walls**: on an area sloping more than ``steep_slope_deg`` a stamp's roll-off slides down
  the wall, so the laminator rolls it with the roller.
* **margins**: the stamp needs room to roll off; within ``stamp_runout_m`` of the area's border (an
  edge or the mould's rim) the laminator sweeps with the squeegee blade instead.
* **the rest of an area**: the stamp.

These are per region, from the local geometry (slope, distance to the border, fillet radius),
while the rules decide once per feature from the feature's size and curvature.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .regions import Region


@dataclass(frozen=True)
class LaminatorPrefs:
    steep_slope_deg: float = 35.0  # walls steeper than this are rolled
    stamp_runout_m: float = 0.045  # half the stamp's 70 mm working width and 10 mm to roll off in
    roller_radius_m: float = 0.008  # the built-in roller (plugins/tools.py)


def expert_tool(region: Region, prefs: LaminatorPrefs = LaminatorPrefs()) -> tuple[str, str]:
    """(tool kind, why) the expert uses on ``region``."""
    if region.feature_kind == "outside":
        return "squeegee", "outside edge: the blade pulls the ply round it"
    if region.feature_kind == "inside":
        if region.fillet_radius_m >= prefs.roller_radius_m:
            return "roller", (
                f"inside edge, fillet {region.fillet_radius_m * 1000:.1f} mm ≥ roller radius {prefs.roller_radius_m * 1000:.1f} mm"
            )
        return "squeegee", f"inside edge tighter than the roller (fillet {region.fillet_radius_m * 1000:.1f} mm): the blade's tip"
    slope = math.degrees(region.slope_rad)
    if slope > prefs.steep_slope_deg:
        return "roller", f"wall at {slope:.0f}° > {prefs.steep_slope_deg:.0f}°: a stamp would slide, so it is rolled"
    if region.border_m < prefs.stamp_runout_m:
        return "squeegee", (
            f"{region.border_m * 1000:.0f} mm from the border < {prefs.stamp_runout_m * 1000:.0f} mm: "
            "no room to roll the stamp off, swept with the blade"
        )
    return "stamp", f"open area ({slope:.0f}°, {region.border_m * 1000:.0f} mm from the border): the stamp"
