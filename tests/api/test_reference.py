"""The recipe reference from the schemas: ``drapecell skills --json`` and ``drapecell schema``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drapecell.core.skill import Plan, plain

ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drapecell.core.cli", *args], capture_output=True, text=True, timeout=300)


def test_skills_json_prints_each_skills_parameter_schema():
    done = cli("skills", "--json")
    assert done.returncode == 0, done.stderr
    skills = json.loads(done.stdout)
    assert {"move", "squeegee", "roller", "stamp", "auto_drape", "grid_wave_drape"} <= set(skills)
    params = skills["auto_drape"]["params"]
    assert params["additionalProperties"] is False and "force_n" in params["properties"]
    assert "[N]" in params["properties"]["stamp_force_n"]["description"]
    assert skills["auto_drape"]["plugin"] == "skill_auto_drape"


def test_the_recipe_schema_accepts_the_example_recipes_and_refuses_a_bad_param(tmp_path):
    jsonschema = pytest.importorskip("jsonschema")
    yaml = pytest.importorskip("ruamel.yaml")
    out = tmp_path / "recipe.schema.json"
    done = cli("schema", "--out", str(out))
    assert done.returncode == 0, done.stderr
    schema = json.loads(out.read_text())
    validator = jsonschema.Draft202012Validator(schema)
    for path in sorted((ROOT / "examples" / "recipes").glob("*.yaml")):
        data = yaml.YAML(typ="safe").load(path.read_text())
        errors = [e.message for e in validator.iter_errors(data)]
        assert not errors, (path.name, errors)
    bad = yaml.YAML(typ="safe").load((ROOT / "examples" / "recipes" / "omega_stringer_auto_drape.yaml").read_text())
    bad["steps"][0]["params"] = {"selectr": "rules"}
    assert any("selectr" in e.message for e in validator.iter_errors(bad))


def test_plan_metrics_are_recorded_as_plain_json():
    plan = Plan("s", "arm", [], metrics={"a": np.float64(1.5), "b": np.arange(3), "c": (np.int64(2), None), "d": {"e": np.bool_(True)}})
    record = plan.metrics_record()
    assert record == {"a": 1.5, "b": [0, 1, 2], "c": [2, None], "d": {"e": True}}
    assert json.loads(json.dumps(record)) == record
    assert plain(object()).startswith("<object")
