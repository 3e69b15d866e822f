"""The rule-based tool selector: the papers' choices as explicit, checkable rules.

Outside edges get the squeegee, inside edges the roller (its radius no larger than the fillet),
large flat or single-curved areas the stamp, and a whole ply on a gently double-curved surface
the suction grid (FlexDraper: small to medium curvature). Every rule is a :class:`Check` with its
numbers; a feature no tool passes goes to the human with the checks that failed. When the
combined tool's faces pass the same checks it is named as the no-tool-change alternative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drapecell.api import (
    HUMAN,
    AreaFeature,
    Check,
    Decision,
    EdgeFeature,
    Features,
    Material,
    RollerSpec,
    Selection,
    SqueegeeSpec,
    StampSpec,
    SuctionGridSpec,
    face_of,
    hookimpl,
    is_multi_face,
    predicted_max_shear_rad,
)


@dataclass(frozen=True)
class RuleParams:
    contour_tolerance_m: float = 0.0025  # FlexDraper's ±2.5 mm: how far a straight tool may leave a curved line
    shear_margin: float = 0.8  # draping may use this share of the locking angle
    grid_min_cups: int = 3  # a ply must span at least this many cups each way


def _deg(rad: float) -> str:
    return f"{math.degrees(rad):.1f}°"


def _mm(m: float) -> str:
    return "∞" if not math.isfinite(m) or m > 1e3 else f"{m * 1000:.1f} mm"


class RuleSelector:
    name = "rules"

    def __init__(self, params: RuleParams = RuleParams()):
        self.params = params

    # --- the rules ---------------------------------------------------------------------------
    def _course(self, width: float, edge: EdgeFeature) -> Check:
        r = edge.line_radius_m
        sag = 0.0 if math.isinf(r) else width * width / (8.0 * r)
        return Check(
            "follows the edge's course",
            sag <= self.params.contour_tolerance_m,
            f"a {_mm(width)} wide tool on a line curving at radius {_mm(r)} leaves it by "
            f"{_mm(sag)} (tolerance {_mm(self.params.contour_tolerance_m)})",
        )

    def _squeegee_checks(self, tool: SqueegeeSpec, edge: EdgeFeature) -> list[Check]:
        return [
            Check("edge is outside", edge.kind == "outside", f"edge bends {'away from' if edge.kind == 'outside' else 'towards'} the ply"),
            self._course(tool.blade_width_m, edge),
        ]

    def _roller_checks(self, tool: RollerSpec, edge: EdgeFeature) -> list[Check]:
        if edge.sharp:
            fit = Check(
                "roller fits the fillet",
                False,
                f"the inside edge is sharp (no fillet resolved; mesh resolves radii above {_mm(edge.resolution_m)}); no roller reaches its bottom",
            )
        else:
            fit = Check(
                "roller fits the fillet",
                tool.radius_m <= edge.radius_m,
                f"roller radius {_mm(tool.radius_m)} vs fillet radius {_mm(edge.radius_m)}",
            )
        return [
            Check("edge is inside", edge.kind == "inside", f"edge bends {'towards' if edge.kind == 'inside' else 'away from'} the ply"),
            fit,
            self._course(tool.width_m, edge),
        ]

    def _stamp_checks(self, tool: StampSpec, area: AreaFeature) -> list[Check]:
        return [
            Check("area is flat or single-curved", area.family == "flat_or_single_curved", f"area is {area.kind.replace('_', '-')}"),
            Check(
                "stamp fits in the area",
                area.inscribed_width_m >= tool.working_width_m,
                f"area {_mm(area.inscribed_width_m)} wide inside vs stamp {_mm(tool.working_width_m)}",
            ),
            Check(
                "stamp rolls off on the curvature",
                area.max_curvature_per_m * tool.rolloff_radius_m <= 1.0,
                f"tightest area radius {_mm(math.inf if area.max_curvature_per_m <= 0 else 1 / area.max_curvature_per_m)} "
                f"vs roll-off radius {_mm(tool.rolloff_radius_m)}",
            ),
        ]

    def _grid_checks(self, grid: SuctionGridSpec, area: AreaFeature, material: Material) -> list[Check]:
        span_long, span_short = max(grid.span_m), min(grid.span_m)
        reach_long, reach_short = span_long + grid.cup_diameter_m, span_short + grid.cup_diameter_m
        length, width = max(area.extent_m), min(area.extent_m)
        need = (self.params.grid_min_cups - 1) * grid.pitch_m
        r_min = math.inf if area.max_curvature_per_m <= 0 else 1.0 / area.max_curvature_per_m
        sag = grid.pitch_m**2 / (8.0 * r_min)
        shear = predicted_max_shear_rad(area)
        allowed = self.params.shear_margin * material.locking_angle_rad
        return [
            Check(
                "ply fits the grid",
                length <= reach_long and width <= reach_short,
                f"ply {_mm(length)} × {_mm(width)} vs grid reach {_mm(reach_long)} × {_mm(reach_short)}",
            ),
            Check(
                "ply spans enough cups",
                width >= need,
                f"ply {_mm(width)} wide needs {_mm(need)} for {self.params.grid_min_cups} cups across",
            ),
            Check(
                "height within the actuator stroke",
                area.height_range_m <= grid.stroke_m,
                f"height range {_mm(area.height_range_m)} vs stroke {_mm(grid.stroke_m)}",
            ),
            Check(
                "cups tilt to the surface",
                area.max_normal_tilt_rad <= grid.cup_tilt_max_rad,
                f"surface tilts {_deg(area.max_normal_tilt_rad)} vs cup joints ±{_deg(grid.cup_tilt_max_rad)}",
            ),
            Check(
                "curvature gentle for the cup pitch",
                sag <= self.params.contour_tolerance_m,
                f"at radius {_mm(r_min)} the ply sags {_mm(sag)} between cups {_mm(grid.pitch_m)} apart "
                f"(tolerance {_mm(self.params.contour_tolerance_m)})",
            ),
            self._shear_check(area, material, shear, allowed),
        ]

    def _shear_check(self, area: AreaFeature, material: Material, shear: float, allowed: float) -> Check:
        return Check(
            "drapable without wrinkles",
            shear <= allowed,
            f"predicted shear {_deg(shear)} (∫K = {area.gaussian_integral:.3f} sr) vs "
            f"{self.params.shear_margin:.0%} of the {material.name} locking angle {_deg(material.locking_angle_rad)}",
        )

    # --- the selector --------------------------------------------------------------------------
    def select(self, features: Features, tools: dict, material: Material = Material()) -> Selection:
        by_kind: dict[str, list] = {}
        for t in tools.values():
            by_kind.setdefault(t.kind, []).append(t)
        combined = [t for t in tools.values() if is_multi_face(t)]  # faces of one tool: no tool change between them
        decisions = [self._edge(e, by_kind, combined) for e in features.edges]
        decisions += [self._area(a, by_kind, combined, material) for a in features.areas]
        notes = []
        robot = [d for d in decisions if d.tool != HUMAN and getattr(tools.get(d.tool), "contact", False)]
        for c in combined:
            if robot and all(d.alternative and d.alternative.startswith(c.name + ".") for d in robot):
                notes.append(f"the combined tool {c.name!r} can do all {len(robot)} contact-tool features without a tool change")
        human = [d.feature_id for d in decisions if d.tool == HUMAN]
        if human:
            notes.append(f"for the human: {', '.join(human)}")
        return Selection(self.name, decisions, notes)

    def _pick(self, feature, kind: str, candidates: list, check, combined: list, fallback: list[Check]) -> Decision:
        tried: list[Check] = list(fallback)
        for tool in candidates:
            checks = check(tool)
            if all(c.passed for c in checks):
                alt = self._combined_face(kind, check, combined)
                return Decision(feature.id, feature.kind, tool.name, kind, f"{kind}: " + "; ".join(c.detail for c in checks), checks, alt)
            tried += [Check(f"{tool.name}: {c.rule}", c.passed, c.detail) for c in checks]
        return Decision(
            feature.id, feature.kind, HUMAN, HUMAN, "no tool suits: " + "; ".join(c.detail for c in tried if not c.passed), tried
        )

    def _combined_face(self, kind: str, check, combined: list) -> str | None:
        for c in combined:
            face = face_of(c, kind)
            if face is not None and all(x.passed for x in check(face)):
                return face.name
        return None

    def _edge(self, edge: EdgeFeature, by_kind: dict, combined: list) -> Decision:
        if edge.kind == "outside":
            return self._pick(
                edge,
                "squeegee",
                by_kind.get("squeegee", []),
                lambda t: self._squeegee_checks(t, edge),
                combined,
                [] if by_kind.get("squeegee") else [Check("a squeegee is available", False, "no squeegee offered")],
            )
        return self._pick(
            edge,
            "roller",
            by_kind.get("roller", []),
            lambda t: self._roller_checks(t, edge),
            combined,
            [] if by_kind.get("roller") else [Check("a roller is available", False, "no roller offered")],
        )

    def _area(self, area: AreaFeature, by_kind: dict, combined: list, material: Material) -> Decision:
        if area.family == "flat_or_single_curved":
            d = self._pick(area, "stamp", by_kind.get("stamp", []), lambda t: self._stamp_checks(t, area), combined, [])
            if d.tool != HUMAN:
                return d
            # narrower than the stamp: the squeegee blade sweeps a narrow strip flat
            strip = lambda t: [  # noqa: E731
                Check("area is flat or single-curved", True, f"area is {area.kind.replace('_', '-')}"),
                Check(
                    "blade fits the strip",
                    t.blade_width_m <= max(area.inscribed_width_m, 1e-9) * 2.0,
                    f"strip {_mm(area.inscribed_width_m)} wide, too narrow for the stamp; blade {_mm(t.blade_width_m)}",
                ),
            ]
            d2 = self._pick(area, "squeegee", by_kind.get("squeegee", []), strip, combined, d.checks)
            return d2
        shear = predicted_max_shear_rad(area)
        allowed = self.params.shear_margin * material.locking_angle_rad
        if shear > allowed:
            check = self._shear_check(area, material, shear, allowed)
            return Decision(
                area.id, area.kind, HUMAN, HUMAN, f"no tool suits: {check.detail}; the ply must be darted or draped by hand", [check]
            )
        return self._pick(
            area,
            "suction_grid",
            by_kind.get("suction_grid", []),
            lambda t: self._grid_checks(t, area, material),
            [],
            [] if by_kind.get("suction_grid") else [Check("a suction grid is available", False, "no grid offered")],
        )


@hookimpl
def drapecell_register_tool_selectors() -> list:
    return [RuleSelector()]
