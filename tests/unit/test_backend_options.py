"""Backend options: one pydantic model per backend checks `drapecell driver --option` and a
recipe's driver entry alike; errors name the option (CLI) or its FILE:LINE:COL (recipe)."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import Field, ValidationError
from typer.testing import CliRunner

from drapecell.core.cli import app
from drapecell.core.driver_api import (
    BackendOptions,
    DriverBackend,
    describe_options,
    option_error_lines,
    option_pairs,
    parse_option_pairs,
)
from drapecell.core.errors import DrapecellError, RecipeError
from drapecell.core.plugins import load_plugins
from drapecell.core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[2]
HOST = load_plugins(autoload=True, allow=[])


class ArmOptions(BackendOptions):
    host: str = Field(description="controller address")
    servo_gain: float = Field(default=300.0, ge=100.0, le=2000.0, description="servoJ proportional gain")
    lookahead_s: float = Field(default=0.1, ge=0.03, le=0.2, description="servoJ lookahead time [s]")
    joints_deg: list[float] | None = Field(default=None, description="a start pose [deg]")
    dry: bool = False


def _serve(bus, options, stop):  # pragma: no cover - never run: these tests only validate
    raise AssertionError("not started in these tests")


ARM = DriverBackend("cobot", "arm_test", _serve, "a test arm", ArmOptions)
BACKENDS = {**HOST.driver_backends(), ARM.name: ARM}


def test_command_line_pairs_become_typed_options():
    raw = parse_option_pairs(["host=10.0.0.2", "servo_gain=500", "dry=true", "joints_deg=[0, -90, 90, -90, -90, 0]"])
    options = ARM.validate_options(raw)
    assert options == ArmOptions(host="10.0.0.2", servo_gain=500.0, dry=True, joints_deg=[0, -90, 90, -90, -90, 0])
    assert options.lookahead_s == 0.1  # the default filled in


@pytest.mark.parametrize(
    "pairs, expected",
    [
        (["servo_gain=500"], "--option host: required"),
        (["host=a", "servo_gian=500"], "--option servo_gian: unknown option (did you mean 'servo_gain'?)"),
        (["host=a", "lookahead_s=1"], "--option lookahead_s: Input should be less than or equal to 0.2"),
        (["host=a", "servo_gain=fast"], "--option servo_gain: Input should be a valid number"),
    ],
)
def test_bad_options_are_one_line_naming_the_option(pairs, expected):
    with pytest.raises(ValidationError) as info:
        ARM.validate_options(parse_option_pairs(pairs))
    lines = option_error_lines(info.value, ArmOptions)
    assert len(lines) == 1 and lines[0].startswith(expected), lines


@pytest.mark.parametrize("pair", ["host", "=1", "joints_deg=[1,"])
def test_malformed_pairs_are_refused(pair):
    with pytest.raises(DrapecellError, match="--option"):
        parse_option_pairs([pair])


def test_a_backend_without_options_refuses_any():
    with pytest.raises(DrapecellError, match="takes no options"):
        BACKENDS["cobot/sim"].validate_options({"host": "x"})


@given(
    st.dictionaries(
        st.sampled_from(["host", "servo_gain", "lookahead_s", "dry"]),
        st.one_of(st.booleans(), st.floats(0.03, 0.2), st.text("ab.0123", min_size=1)),
        max_size=4,
    )
)
def test_what_the_runtime_passes_a_driver_validates_as_the_recipe_did(options):
    """option_pairs (runtime → process) and parse_option_pairs (process) keep the meaning."""
    options = {"host": "h", **options}
    try:
        direct = ArmOptions.model_validate(options)
    except ValidationError:
        return
    args = option_pairs(options)
    via_cli = ArmOptions.model_validate(parse_option_pairs(args[1::2]))
    assert via_cli == direct


def test_list_describes_each_option():
    rows = {r.name: r for r in describe_options(ArmOptions)}
    assert rows["host"].default == "required" and rows["host"].type == "str"
    assert rows["lookahead_s"].default == "0.1" and "[s]" in rows["lookahead_s"].doc
    runner = CliRunner()
    result = runner.invoke(app, ["driver", "--list"])
    assert result.exit_code == 0, result.output
    assert "camera/sim" in result.output and "--option scene=" in result.output


def test_cli_refuses_a_bad_option_in_one_line_exit_2():
    result = CliRunner().invoke(app, ["driver", "camera", "--backend", "sim", "--option", "scnee=x.json"])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines == ["error: camera/sim --option scnee: unknown option (did you mean 'scene'?); options: scene"]


def _recipe(tmp_path: Path, drivers: str) -> Path:
    path = tmp_path / "r.yaml"
    path.write_text(f"""version: 1
name: t
cell:
  drivers:
{drivers}
steps:
  - skill: move
""")
    return path


def test_recipe_options_are_validated_by_the_backend_model_and_located(tmp_path):
    path = _recipe(
        tmp_path,
        """    - {kind: cobot, name: arm, backend: arm_test, options: {host: 10.0.0.2, servo_gain: 50}}
    - kind: camera
      name: top
      options:
        scene: s.json
        fov_deg: 80
    - {kind: grid, name: g, backend: modbus_nope}""",
    )
    with pytest.raises(RecipeError) as info:
        load_recipe(path, backends=BACKENDS)
    found = [f"{p.line}:{p.col}: {p.message}" for p in info.value.problems]
    assert found[0] == "5:89: cell.drivers[0].options.servo_gain: Input should be greater than or equal to 100"
    assert found[1].startswith("10:9: unknown key 'fov_deg'")
    assert found[2].startswith("11:38: cell.drivers[2].backend: no grid driver backend 'modbus_nope' is installed; grid backends: ")
    assert len(found) == 3


def test_good_recipe_options_validate_and_are_kept(tmp_path):
    path = _recipe(tmp_path, "    - {kind: cobot, name: arm, backend: arm_test, options: {host: 10.0.0.2, lookahead_s: 0.05}}")
    recipe = load_recipe(path, backends=BACKENDS)
    assert recipe.model.cell.drivers[0].options == {"host": "10.0.0.2", "lookahead_s": 0.05}
