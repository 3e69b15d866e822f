"""Tool kinds are plugins end to end: a spec of a kind drapecell has never seen works with the
contact library by its own methods, and a kind without a planner is a located error."""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
import pytest

from drapecell.api import (
    PlanningError,
    PluginError,
    RecipeError,
    ToolLimits,
    area_stiffness,
    blade_stiffness,
    face_geometry,
    face_of,
    hookimpl,
    planner_for,
    silicone_stiffness,
    squeegee_geometry,
    tcp_offset,
    tool_faces,
    tool_geometry,
)
from drapecell.core.plugins import PluginRecord, load_plugins
from drapecell.core.recipe import load_recipe

MOULD = __import__("pathlib").Path(__file__).resolve().parents[2] / "examples" / "moulds" / "omega_stringer.ply"


@dataclass(frozen=True)
class Scraper:
    """A kind no built-in knows: a blade sampled like a squeegee, with its own (softer) stiffness."""

    name: str = "scraper"
    blade_width_m: float = 0.01
    blade_thickness_m: float = 0.002
    tip_radius_m: float = 0.001
    tcp_from_flange: np.ndarray = field(default_factory=lambda: tcp_offset(0.15), compare=False)
    limits: ToolLimits = ToolLimits(0.1, 30.0)
    kind: str = "scraper"
    contact: bool = True

    @property
    def working_width_m(self) -> float:
        return self.blade_width_m

    def surface_samples(self):
        return squeegee_geometry(self)

    def area_stiffness_n_m3(self) -> float:
        return 0.5 * blade_stiffness()


def test_a_new_kinds_geometry_and_stiffness_come_from_its_spec():
    spec = Scraper()
    g = face_geometry(spec)
    assert g.name == "scraper" and g.working.any() and (~g.working).any()
    assert area_stiffness(spec) == pytest.approx(0.5 * blade_stiffness())
    assert tool_geometry(spec, spec).points.shape[1] == 3
    assert tool_faces(spec) == (spec,) and face_of(spec, "scraper") is spec and face_of(spec, "roller") is None


def test_built_in_specs_say_their_own_stiffness():
    host = load_plugins()
    tools = host.offered("tool")
    assert area_stiffness(tools["squeegee"]) == pytest.approx(blade_stiffness())
    assert area_stiffness(tools["roller"]) == area_stiffness(tools["stamp"]) == pytest.approx(silicone_stiffness())
    assert [f.kind for f in tool_faces(tools["combined"])] == ["squeegee", "roller", "stamp"]


def test_something_that_is_not_a_contact_face_is_refused_by_name():
    with pytest.raises(TypeError, match="'grid' is not a contact tool face"):
        face_geometry(SimpleNamespace(name="grid"))


def test_built_ins_register_planners_as_a_third_party_would():
    host = load_plugins()
    planners = host.offered("feature_planner")
    assert set(planners) >= {"squeegee", "roller", "stamp", "suction_grid"}
    assert host.owner("feature_planner", "stamp") == "skill_stamp"
    with pytest.raises(PlanningError, match=r"no feature planner for tool kind 'scraper' \(registered: roller, "):
        planner_for(planners, "scraper", "here")


class ScraperPlugin:
    @hookimpl
    def drapecell_register_tools(self):
        return [Scraper()]


def test_mounting_a_kind_without_a_planner_is_located_at_cell_tool(tmp_path):
    host = load_plugins()
    host.register_module("scraper_tool", ScraperPlugin(), PluginRecord("scraper_tool", "test", "test", "0"))
    path = tmp_path / "r.yaml"
    path.write_text(f"""version: 1
name: scraper
cell:
  robot: ur10
  tool: scraper
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
mould:
  mesh: {MOULD}
steps:
  - skill: auto_drape
""")
    with pytest.raises(RecipeError) as caught:
        load_recipe(path, host=host)
    (problem,) = caught.value.problems
    assert (problem.line, problem.col) == (5, 9)
    assert "cell.tool: no feature planner for tool kind 'scraper' of 'scraper'" in problem.message


def test_two_plugins_offering_a_planner_for_one_kind_is_an_error():
    host = load_plugins()

    class Again:
        @hookimpl
        def drapecell_register_feature_planners(self):
            return list(host.offered("feature_planner").values())[:1]

    with pytest.raises(PluginError, match="already offered by plugin"):
        host.register_module("again", Again(), PluginRecord("again", "test", "test", "0"))
