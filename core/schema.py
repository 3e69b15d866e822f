"""The recipe reference, generated from the schemas: each skill's parameters and a JSON Schema for
whole recipes that editors can use (YAML language servers read JSON Schema).

Both come from the installed plugins, so a third-party skill's parameters appear beside the
built-ins' with their descriptions and units.
"""

from __future__ import annotations

import sys
from typing import Any

SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


def skill_schemas(skills: dict[str, Any], owners: dict[str, str] | None = None) -> dict[str, Any]:
    """Skill name → {"plugin", "doc", "params" (the JSON Schema of its ``Params``)}."""
    out = {}
    for name, skill in sorted(skills.items()):
        module = sys.modules.get(type(skill).__module__)
        doc = (type(skill).__doc__ or getattr(module, "__doc__", None) or "").strip().splitlines()
        out[name] = {"plugin": (owners or {}).get(name), "doc": doc[0] if doc else "", "params": skill.Params.model_json_schema()}
    return out


def recipe_schema(skills: dict[str, Any]) -> dict[str, Any]:
    """A JSON Schema for recipe files: the recipe model, with each step's ``params`` checked
    against its skill's parameters (``skill`` picks which)."""
    from .recipe import RecipeModel

    schema = RecipeModel.model_json_schema()
    defs = schema.setdefault("$defs", {})
    variants = []
    for name, skill in sorted(skills.items()):
        params = skill.Params.model_json_schema()
        for key, value in params.pop("$defs", {}).items():
            defs.setdefault(key, value)
        key = f"params_{name}"
        defs[key] = params
        variants.append(
            {
                "if": {"properties": {"skill": {"const": name}}, "required": ["skill"]},
                "then": {"properties": {"params": {"$ref": f"#/$defs/{key}"}}},
            }
        )
    step = defs.get("StepSpec")
    if step is not None:
        step["properties"]["skill"] = {"type": "string", "enum": sorted(skills), "description": "the skill this step runs"}
        step["allOf"] = variants
    schema["$schema"] = SCHEMA_DIALECT
    schema["title"] = "drapecell recipe"
    return schema
