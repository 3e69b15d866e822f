"""The rule-based selector chooses what the papers would, and says why."""

from __future__ import annotations

import dataclasses
import math

import pytest

from drapecell.core.geometry.examples import MOULDS
from drapecell.core.geometry.features import extract_features
from drapecell.core.materials import Material
from drapecell.core.selection import HUMAN


@pytest.fixture(scope="module")
def features():
    return {name: extract_features(build(0.008).mesh) for name, build in MOULDS.items()}


def _choices(selection, features):
    kinds = {f.id: f.kind for f in features.all()}
    return sorted((kinds[d.feature_id], d.tool_kind) for d in selection.decisions)


def test_each_mould_gets_the_papers_tools(host, features):
    tools = host.offered("tool")
    rules = host.offered("tool_selector")["rules"]
    expected = {
        "omega_stringer": {("inside", "roller"), ("outside", "squeegee"), ("flat", "stamp"), ("flat", "squeegee")},
        "tray": {("inside", "roller"), ("outside", "squeegee"), ("flat", "stamp"), ("single_curved", "squeegee")},
        "dome": {("inside", "roller"), ("flat", "stamp"), ("double_curved", HUMAN)},
        "edge_panel": {("double_curved", "suction_grid")},
        "propeller_blade": {("double_curved", HUMAN)},
    }
    for name, f in features.items():
        selection = rules.select(f, tools, Material())
        assert set(_choices(selection, f)) == expected[name], name
        assert all(d.reason for d in selection.decisions)


def test_the_dome_goes_to_the_human_because_it_would_shear_past_locking(host, features):
    selection = host.offered("tool_selector")["rules"].select(features["dome"], host.offered("tool"), Material())
    cap = next(d for d in selection.decisions if d.feature_kind == "double_curved")
    assert cap.tool == HUMAN and "locking angle" in cap.reason
    # a fabric that shears further (hypothetically 85°) would make the cap a grid candidate, and the
    # grid then fails on its own checks (the cap's tilt is beyond the cups' ±40°)
    loose = Material.from_deg("loose weave", 85.0)
    cap2 = next(
        d
        for d in host.offered("tool_selector")["rules"].select(features["dome"], host.offered("tool"), loose).decisions
        if d.feature_kind == "double_curved"
    )
    assert cap2.tool == HUMAN and "cup joints" in cap2.reason


def test_a_roller_larger_than_the_fillet_is_refused(host, features):
    tools = dict(host.offered("tool"))
    big = dataclasses.replace(tools["roller"], radius_m=0.03)
    tools["roller"] = big
    tools.pop("combined")
    selection = host.offered("tool_selector")["rules"].select(features["tray"], tools, Material())
    inside = next(d for d in selection.decisions if d.feature_kind == "inside")
    assert inside.tool == HUMAN
    assert "roller radius 30.0 mm vs fillet radius" in inside.reason


def test_without_a_grid_the_edge_panel_goes_to_the_human(host, features):
    tools = {k: v for k, v in host.offered("tool").items() if k != "suction_grid"}
    d = host.offered("tool_selector")["rules"].select(features["edge_panel"], tools, Material()).decisions[0]
    assert d.tool == HUMAN and "no grid offered" in d.reason


def test_a_ply_too_long_for_the_grid_is_refused(host, features):
    tools = dict(host.offered("tool"))
    tools["suction_grid"] = dataclasses.replace(tools["suction_grid"], cols=8)
    d = host.offered("tool_selector")["rules"].select(features["edge_panel"], tools, Material()).decisions[0]
    assert d.tool == HUMAN and "vs grid reach" in d.reason
    assert math.isclose(tools["suction_grid"].span_m[0], 0.77)
