"""Whatever bytes a recipe file holds, ``drapecell validate`` answers with located lines and exit 2
(or exit 0 for a recipe that is still valid): never a traceback. The CLI is run in-process."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from drapecell.core.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = sorted((ROOT / "examples" / "recipes").glob("*.yaml"))
RUNNER = CliRunner()


def validate(path: Path) -> tuple[int, list[str]]:
    """Exit code and stderr lines of ``drapecell validate PATH``; fails the test on a traceback."""
    result = RUNNER.invoke(app, ["validate", str(path)])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise AssertionError(f"traceback for {path.name}: {result.exception!r}") from result.exception
    assert "Traceback" not in result.output
    return result.exit_code, result.output.splitlines()


def assert_located(path: Path, code: int, lines: list[str]) -> None:
    assert code in (0, 2), (code, lines)
    if code == 2:
        located = [l for l in lines if re.match(rf"^{re.escape(str(path))}:\d+:\d+: \S", l)]
        assert located, lines
        assert all(l in located or re.fullmatch(r"\d+ problem\(s\)", l) for l in lines), lines


BOMB = b"".join(
    f"{n}: &{n} [{', '.join([f'*{p}'] * 9) if p else ', '.join(['x'] * 9)}]\n".encode()
    for p, n in zip(["", "a", "b", "c", "d", "e", "f", "g"], "abcdefgh")
)
DEMO = (ROOT / "examples" / "recipes" / "demo_move.yaml").read_bytes()


@pytest.mark.parametrize(
    "content,expected",
    [
        (DEMO.replace(b"name:", b"na\x00me:", 1), "4:3: YAML: unacceptable character #x0000"),
        (DEMO.replace(b"name:", b"na\x07me:", 1), "4:3: YAML: unacceptable character #x0007"),
        (DEMO + b"# caf\xe9\n", "not UTF-8 text: byte 0xe9"),
        (BOMB + DEMO, "YAML: the document expands to more than"),
        (b"name: " + b"[" * 100_000 + b"]" * 100_000 + b"\n", "1:107: YAML: nested too deeply to read"),
        (b"name: " + b"{a: " * 120 + b"1" + b"}" * 120 + b"\n", "YAML: nested more than 100 levels deep"),
    ],
    ids=["nul", "bell", "latin-1", "alias-bomb", "100k-deep-list", "deep-mapping"],
)
def test_unreadable_recipes_give_one_located_line(tmp_path, content, expected):
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    code, lines = validate(path)
    assert_located(path, code, lines)
    assert code == 2 and any(expected in l for l in lines), lines


MUTATIONS = st.lists(
    st.tuples(st.sampled_from(["insert", "delete", "replace", "duplicate"]), st.floats(0.0, 1.0), st.binary(min_size=1, max_size=4)),
    min_size=1,
    max_size=3,
)


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.sampled_from(EXAMPLES), MUTATIONS)
def test_mutated_example_recipes_exit_0_or_2_never_a_traceback(tmp_path, example, mutations):
    data = bytearray(example.read_bytes())
    for op, where, noise in mutations:
        at = int(where * len(data))
        if op == "insert":
            data[at:at] = noise
        elif op == "delete":
            del data[at : at + len(noise) * 8]
        elif op == "replace":
            data[at : at + len(noise)] = noise
        else:
            data[at:at] = data[at : at + 40]
    path = tmp_path / example.name  # beside nothing: a mould path no longer resolves, a located error too
    path.write_bytes(bytes(data))
    code, lines = validate(path)
    assert_located(path, code, lines)
