"""What the package offers drapecell: the spatula tool, its feature planner, the ``rules+spatula`` selector."""

from __future__ import annotations

from drapecell.api import FeaturePlanner, hookimpl

from .planner import plan_corner
from .selector import SpatulaSelector
from .spec import spatula


@hookimpl
def drapecell_register_tools() -> list:
    return [spatula()]


@hookimpl
def drapecell_register_feature_planners() -> list:
    return [FeaturePlanner("spatula", ("inside",), plan_corner, default_force_n=20.0)]


@hookimpl
def drapecell_register_tool_selectors() -> list:
    return [SpatulaSelector()]
