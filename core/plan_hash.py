"""What a plan was made from, as content hashes: the recipe, the mould, the robot, the tools, drapecell.

A plan written by `drapecell plan` is executed by `drapecell run --plan` only when every one of
these still hashes the same, so a reviewed plan is the plan that runs; a mismatch names the part
that changed. The same hashes key the plan cache (core/plan_cache.py). Each part is a SHA-256 of
bytes that decide the plan:

- ``recipe``: the recipe file's text (steps, parameters, cell, start pose, safety caps);
- ``mould``: the mould mesh file's bytes (its pose and units are in the recipe);
- ``robot``: the robot model's name and URDF bytes;
- ``tool <name>``: every tool spec the plugins offer, field by field (a changed face or limit);
- ``drapecell``: the installed version, the planning source code (core, skills, plugins) and every
  loaded plugin's distribution and version — a planner that changed may plan differently.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from enum import Enum
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from .plugins import PluginHost
from .recipe import Recipe
from .robot import robot_urdf

SOURCE_FOLDERS = ("core", "skills", "plugins")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def canonical(value: Any) -> Any:
    """A JSON-able form of a tool spec (frozen dataclasses of floats, arrays and nested specs) that
    is the same for equal specs in any process: floats as their exact repr, arrays as lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {"__type__": type(value).__qualname__, **{f.name: canonical(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, np.ndarray):
        return [canonical(v) for v in value.tolist()]
    if isinstance(value, (list, tuple)):
        return [canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): canonical(v) for k, v in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, Enum):
        return value.value
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (bool, int, str)) or value is None:
        return value
    if isinstance(value, np.integer):
        return int(value)
    return f"{type(value).__qualname__}:{value!r}"


@lru_cache(maxsize=1)
def source_hash() -> str:
    """SHA-256 over the planning source files of the installed drapecell (path and bytes of each)."""
    import drapecell.core

    root = Path(drapecell.core.__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for folder in SOURCE_FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def drapecell_version() -> str:
    try:
        return metadata.version("drapecell")
    except metadata.PackageNotFoundError:  # a source tree without an install
        return "unknown"


def plan_inputs(recipe: Recipe, host: PluginHost) -> dict[str, str]:
    """Part name → SHA-256 of what the plan of ``recipe`` depends on (see the module docstring)."""
    model = recipe.model
    parts = {"recipe": _sha256(recipe.text.encode())}
    if model.mould is not None:
        parts["mould"] = _sha256(recipe.resolve(model.mould.mesh).read_bytes())
    parts["robot"] = _sha256(model.cell.robot.encode() + b"\0" + robot_urdf(model.cell.robot).read_bytes())
    for name, spec in sorted(host.offered("tool").items()):
        parts[f"tool {name}"] = _sha256(json.dumps(canonical(spec), sort_keys=True).encode())
    plugins = sorted((r.name, r.distribution, r.version, r.status) for r in host.records)
    parts["drapecell"] = _sha256(json.dumps([drapecell_version(), source_hash(), plugins]).encode())
    return parts


def plan_key(inputs: dict[str, str]) -> str:
    """One hash over all parts: the plan cache's key."""
    return _sha256(json.dumps(inputs, sort_keys=True).encode())


def what_changed(planned: dict[str, str], now: dict[str, str]) -> list[str]:
    """The parts whose hash differs (or that one side lacks), in a stable order, as a person reads them."""
    changed = []
    for part in list(dict.fromkeys([*planned, *now])):
        if planned.get(part) != now.get(part):
            if part not in planned:
                changed.append(f"{part} (new since the plan)")
            elif part not in now:
                changed.append(f"{part} (gone since the plan)")
            else:
                changed.append(part)
    return changed
