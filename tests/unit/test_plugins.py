"""Plugin loading, tested with fake entry points (nothing is installed)."""

from __future__ import annotations

import importlib.metadata as md
import sys
import types

import pytest

from drapecell.core.hookspecs import hookimpl
from drapecell.core.plugins import load_plugins


def fake_module(name: str, **attrs) -> str:
    module = types.ModuleType(name)
    for key, value in attrs.items():
        setattr(module, key, value)
    sys.modules[name] = module
    return name


class Skill:
    def __init__(self, name: str) -> None:
        self.name = name


@pytest.fixture
def entry_points():
    good = fake_module("fake_good", drapecell_register_skills=hookimpl(lambda: [Skill("wave")]))
    typo = fake_module("fake_typo", drapecell_register_skils=hookimpl(lambda: [Skill("x")]))
    clash = fake_module("fake_clash", drapecell_register_skills=hookimpl(lambda: [Skill("wave")]))
    boom = fake_module("fake_boom", drapecell_register_skills=hookimpl(lambda: 1 / 0))
    eps = [
        md.EntryPoint("good", good, "drapecell"),
        md.EntryPoint("typo", typo, "drapecell"),
        md.EntryPoint("zclash", clash, "drapecell"),
        md.EntryPoint("boom", boom, "drapecell"),
        md.EntryPoint("missing", "no_such_module_anywhere", "drapecell"),
    ]
    yield eps
    for name in ("fake_good", "fake_typo", "fake_clash", "fake_boom"):
        sys.modules.pop(name, None)


def test_broken_plugins_are_reported_by_name_and_the_rest_load(entry_points):
    host = load_plugins(autoload=True, allow=[], entry_points=entry_points)
    records = {r.name: r for r in host.records}
    assert records["good"].status == "loaded" and records["good"].kinds == ["skill"]
    assert list(host.skills()) == ["wave"]
    assert records["typo"].status == "failed"
    assert "unknown hook drapecell_register_skils (did you mean drapecell_register_skills?)" in records["typo"].error
    assert records["zclash"].status == "failed" and "already offered by plugin 'good'" in records["zclash"].error
    assert records["boom"].status == "failed" and "ZeroDivisionError" in records["boom"].error
    assert records["missing"].status == "failed" and "import failed" in records["missing"].error
    assert {r.name for r in host.failures()} == {"typo", "zclash", "boom", "missing"}


def test_autoload_off_loads_only_the_allow_list(entry_points):
    host = load_plugins(autoload=False, allow=["good", "not_installed"], entry_points=entry_points)
    records = {r.name: r for r in host.records}
    assert records["good"].status == "loaded"
    assert records["typo"].status == "skipped" and records["boom"].status == "skipped"
    assert records["not_installed"].status == "failed" and "allowed but not installed" in records["not_installed"].error


def test_environment_switches(entry_points, monkeypatch):
    monkeypatch.setenv("DRAPECELL_DISABLE_PLUGIN_AUTOLOAD", "1")
    monkeypatch.setenv("DRAPECELL_PLUGINS", "good")
    host = load_plugins(entry_points=entry_points)
    assert [r.name for r in host.records if r.status == "loaded"] == ["good"]


def test_event_hooks_isolate_a_raising_recorder():
    calls = []
    recorder = fake_module("fake_recorder", drapecell_run_finished=hookimpl(lambda run_id, status: 1 / 0))
    listener = fake_module("fake_listener", drapecell_run_finished=hookimpl(lambda status: calls.append(status)))
    eps = [md.EntryPoint("rec", recorder, "drapecell"), md.EntryPoint("listen", listener, "drapecell")]
    host = load_plugins(autoload=True, allow=[], entry_points=eps)
    problems = host.notify("drapecell_run_finished", run_id="r", status="succeeded", run_dir="/tmp")
    assert calls == ["succeeded"]
    assert len(problems) == 1 and "plugin 'rec' raised ZeroDivisionError" in problems[0]


def test_installed_builtins_register_through_the_entry_point_group():
    host = load_plugins(autoload=True, allow=[])
    assert "move" in host.skills()
    assert "cobot/sim" in host.driver_backends()
    assert all(r.distribution == "drapecell" for r in host.records if r.name in ("skill_move", "driver_cobot_sim"))
