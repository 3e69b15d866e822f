"""``drapecell analyze``: a mould's features and the tool chosen for each, as JSON and a picture.

A plain function, so the CLI, a notebook and the tests all run the same thing. Tools and the
selector come from the plugin host, like everything else a cell is configured with.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import PluginError
from ..materials import Material
from .features import FeatureParams, extract_features
from .mesh import load_mesh


def analyze(
    mesh_path: str | Path,
    *,
    units: str = "m",
    out_dir: str | Path | None = None,
    selector: str = "rules",
    material: Material = Material(),
    params: FeatureParams = FeatureParams(),
    host: Any = None,
    flip: bool = False,
    drape_side: Any = None,
    drape_within_deg: float | None = None,
) -> dict:
    """Extract features of the mesh at ``mesh_path``, choose tools, and (with ``out_dir``) write
    ``<stem>.analysis.json`` and ``<stem>.analysis.png`` there. Returns the JSON document."""
    if host is None:
        from ..plugins import load_plugins

        host = load_plugins()
    tools = host.offered("tool")
    selectors = host.offered("tool_selector")
    if selector not in selectors:
        have = ", ".join(selectors) or "none"
        raise PluginError(selector, f"no tool selector of that name is installed (have: {have}); install its plugin or name another")
    mesh = load_mesh(mesh_path, units=units, flip=flip, drape_side=drape_side, drape_within_deg=drape_within_deg)
    features = extract_features(mesh, params)
    chooser = selectors[selector]
    # a selector that cuts regions out of the surface (rules+predictor) is handed the mesh too
    selection = chooser.select(features, tools, material, **({"mesh": mesh} if getattr(chooser, "needs_mesh", False) else {}))
    doc = {
        "mesh": str(mesh_path),
        "units_declared": units,
        "flipped": flip,
        "drape_side": drape_side,
        "material": {"name": material.name, "locking_angle_deg": float(np.degrees(material.locking_angle_rad))},
        "tools": sorted(tools),
        "features": features.as_dict(),
        "selection": selection.as_dict(),
    }
    if out_dir is not None:
        from .render import render

        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        stem = Path(mesh_path).stem
        (out / f"{stem}.analysis.json").write_text(to_json(doc) + "\n")
        kinds = {d.feature_id: d.tool_kind for d in selection.decisions}
        png = out / f"{stem}.analysis.png"
        render(mesh, features, kinds, png, f"{stem}: {len(features.edges)} edges, {len(features.areas)} areas")
        doc["picture"] = str(png)
    return doc


def to_json(doc: dict) -> str:
    """Strict JSON: arrays as lists, infinities and NaN as null."""
    return json.dumps(_clean(doc), indent=1, allow_nan=False)


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def summary_lines(doc: dict) -> list[str]:
    """One line per decision, for the terminal."""
    out = []
    for d in doc["selection"]["decisions"]:
        out.append(f"{d['feature']:8s} {d['feature_kind']:14s} -> {d['tool']:14s} {d['reason']}")
    out += [f"note: {n}" for n in doc["selection"]["notes"]]
    return out
