"""Plan contexts for the contact skills without a cell: a recipe text, planned as `drapecell plan` does."""

from __future__ import annotations

from pathlib import Path


from drapecell.core.planning import PlanScene, initial_joints
from drapecell.core.plugins import load_plugins
from drapecell.core.recipe import load_recipe

ROOT = Path(__file__).resolve().parents[2]
MOULDS = ROOT / "examples" / "moulds"

# where each example mould sits in the UR10's base frame in the tests (as in the example recipes)
POSES = {
    "omega_stringer": "{position: [-0.55, -0.3, 0.0], rpy_deg: [0, 0, 90]}",
}


def recipe_text(mould: str, tool: str, steps: str, pose: str | None = None) -> str:
    return f"""version: 1
name: test-{mould}
cell:
  id: sim
  robot: ur10
  tool: {tool}
  drivers:
    - {{kind: cobot, name: arm, backend: sim}}
  initial_joints_deg: [0, -90, 90, -90, -90, 0]
mould:
  mesh: {MOULDS / (mould + ".ply")}
  pose: {pose or POSES[mould]}
steps:
{steps}
"""


_HOST = None


def host():
    global _HOST
    if _HOST is None:
        _HOST = load_plugins()
    return _HOST


def context(tmp_path: Path, mould: str, tool: str, steps: str = "  - skill: auto_drape\n", pose: str | None = None):
    """(skills, recipe, PlanContext of step 0) for a recipe on ``mould`` with ``tool`` mounted."""
    path = tmp_path / "recipe.yaml"
    path.write_text(recipe_text(mould, tool, steps, pose))
    skills = host().skills()
    recipe = load_recipe(path, host=host())
    ctx = PlanScene.of(recipe, host()).context(0, "arm", initial_joints(recipe))
    return skills, recipe, ctx
