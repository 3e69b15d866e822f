"""`drapecell analyze`: JSON and picture for a mould, and one-line errors."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from drapecell.core.geometry.analyze import analyze
from drapecell.core.geometry.examples import MOULDS
from drapecell.core.geometry.mesh import Mesh, save_mesh


@pytest.fixture(scope="module")
def tray_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "tray.ply"
    save_mesh(MOULDS["tray"](0.01).mesh, path)
    return path


def test_analyze_writes_json_and_picture(tmp_path, tray_file, host):
    doc = analyze(tray_file, out_dir=tmp_path, host=host)
    data = json.loads((tmp_path / "tray.analysis.json").read_text())
    assert data["selection"]["decisions"] == json.loads(json.dumps(data["selection"]["decisions"]))
    tools = {d["feature_kind"]: d["tool_kind"] for d in data["selection"]["decisions"]}
    assert tools["inside"] == "roller" and tools["outside"] == "squeegee"
    png = (tmp_path / "tray.analysis.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20000
    assert doc["features"]["triangles"] > 0


def test_cli_prints_decisions_and_refuses_bad_input_in_one_line(tmp_path, tray_file):
    from drapecell.core.cli import app

    runner = CliRunner()
    result = runner.invoke(app, ["analyze", str(tray_file), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout)["selection"]["selector"] == "rules"
    mm = tmp_path / "mm.ply"
    ex = MOULDS["tray"](0.02).mesh
    save_mesh(Mesh(ex.vertices * 1000, ex.faces), mm)
    result = runner.invoke(app, ["analyze", str(mm)])
    assert result.exit_code == 2
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "units='mm'" in lines[0]
