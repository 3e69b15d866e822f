"""The public plugin surface: built-in skills and plugins import only ``drapecell.api``, and every
name the API lists resolves."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
BUILT_INS = sorted([*ROOT.glob("skills/**/*.py"), *ROOT.glob("plugins/**/*.py")])
ALLOWED = "drapecell.api"


def drapecell_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import of drapecell (or a relative one) anywhere in the file."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.ImportFrom):
            module = "." * node.level + (node.module or "")
            if node.level or module.split(".")[0] == "drapecell":
                found.append((node.lineno, module))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "drapecell"]
    return found


def test_there_are_built_ins_to_check():
    names = {p.stem for p in BUILT_INS}
    assert {"auto_drape", "squeegee", "roller", "stamp", "tools", "selector_rules"} <= names


@pytest.mark.parametrize("path", BUILT_INS, ids=lambda p: str(p.relative_to(ROOT)))
def test_a_built_in_skill_or_plugin_imports_only_the_public_api(path):
    bad = [f"{path.relative_to(ROOT)}:{line}: imports {module}" for line, module in drapecell_imports(path) if module != ALLOWED]
    assert not bad, "\n".join(bad)


EXAMPLES = sorted(p for p in ROOT.glob("examples/plugins/*/**/*.py") if "build" not in p.relative_to(ROOT).parts)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: str(p.relative_to(ROOT)))
def test_the_example_plugins_use_only_the_public_api_and_the_testing_helpers(path):
    allowed = {ALLOWED, "drapecell.testing"} if "tests" in path.parts else {ALLOWED}
    own = path.relative_to(ROOT).parts[2].replace("-", "_")  # the example's own package
    bad = [
        f"{path.relative_to(ROOT)}:{line}: imports {module}"
        for line, module in drapecell_imports(path)
        if module not in allowed and not module.startswith(".") and not module.startswith(own)
    ]
    assert not bad, "\n".join(bad)


def test_the_check_itself_catches_internal_relative_and_plain_imports(tmp_path):
    sample = tmp_path / "bad.py"
    sample.write_text(
        "from drapecell.core.skill import Plan\nfrom . import roller\nimport drapecell.core.tools\n"
        "def f():\n    from drapecell.api import Plan\n"
    )
    assert [m for _, m in drapecell_imports(sample)] == ["drapecell.core.skill", ".", "drapecell.core.tools", "drapecell.api"]


def test_every_name_in_all_resolves_and_nothing_else_is_offered():
    import drapecell.api as api

    assert len(api.__all__) == len(set(api.__all__))
    for name in api.__all__:
        assert getattr(api, name) is not None, name
    with pytest.raises(AttributeError):
        api.not_a_name  # noqa: B018


def test_importing_the_api_is_cheap():
    """A tool or selector plugin importing ``drapecell.api`` does not pull in IK, the contact model or torch."""
    code = (
        "import sys, drapecell.api as a; from drapecell.api import hookimpl, ToolLimits; "
        "print(sorted(m for m in ('placo', 'pinocchio', 'open3d', 'torch', 'drapecell.core.contact.strokes') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
