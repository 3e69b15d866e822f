"""Checks a contact skill runs before anything starts (``Skill.check``): the features it names
exist on the mould, the mounted tool has the face it needs. Each returns ``[(loc, message)]`` as
``check`` does; a ``loc`` starting with ``"/"`` points outside the step's params."""

from __future__ import annotations

import difflib
from typing import Any

from ..tools import face_of, tool_faces

Found = list[tuple[tuple[Any, ...], str]]


def feature_problems(ctx: Any, ids: list[str] | None, loc: tuple[Any, ...], skill: str) -> Found:
    """Every id in ``ids`` (at ``loc``, or ``loc + (k,)`` for a list) must be a feature of the mould."""
    if ids is None:
        return []
    if getattr(ctx.recipe, "mould", None) is None:
        return [(loc, f"{skill} needs the recipe's mould (no 'mould' section)")]
    features = ctx.features()
    if features is None:
        return []  # the mould section itself is reported
    known = [f.id for f in features.all()]
    out: Found = []
    for k, fid in enumerate(ids):
        if fid not in known:
            hint = difflib.get_close_matches(fid, known, n=1)
            out.append(
                (
                    (*loc, k) if len(ids) > 1 or loc[-1:] != ("feature",) else loc,
                    f"the mould has no feature {fid!r}"
                    + (f" (did you mean {hint[0]!r}?)" if hint else "")
                    + f"; its features: {', '.join(known) or 'none'}",
                )
            )
    return out


def mounted_problems(ctx: Any, kinds: tuple[str, ...] | None, skill: str) -> Found:
    """A tool is mounted (``cell.tool``) and, when ``kinds`` is given, has a face of one of them.
    An unknown ``cell.tool`` is reported by the recipe's own check, once."""
    cell = ctx.recipe.cell
    if cell.tool is None:
        return [(("/", "cell"), f"{skill} needs a mounted tool: set cell.tool")]
    tool = ctx.tools.get(cell.tool)
    if tool is None or kinds is None:
        return []
    if not any(face_of(tool, k) is not None for k in kinds):
        have = ", ".join(sorted({getattr(f, "kind", "?") for f in tool_faces(tool)}))
        return [(("/", "cell", "tool"), f"{cell.tool!r} has no {' or '.join(kinds)} face for {skill} (its faces: {have})")]
    return []
