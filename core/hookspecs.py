"""Every hook drapecell calls, in one module; each docstring is the contract.

Hooks are keyword-only and an implementation takes only the arguments it names, so a hook can
gain arguments without breaking existing plugins. Registration hooks return what a plugin
offers (a list); event hooks let recorders and dashboards follow a run and must not block.
Safety is not a hook: the runtime starts and watches the safety monitor itself.
"""

from __future__ import annotations

from typing import Any

import pluggy

PROJECT = "drapecell"
ENTRY_POINT_GROUP = "drapecell"

hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

# ---------------------------------------------------------------------------------------------
# registration: what a plugin offers
# ---------------------------------------------------------------------------------------------


@hookspec
def drapecell_register_skills() -> list[Any]:
    """Return skill objects (see ``drapecell.core.skill.Skill``).

    Each has a unique ``name`` (what a recipe's ``skill:`` names), a pydantic ``Params`` model,
    ``plan(ctx, params)`` and ``execute(plan, cell, control)``. Two plugins offering the same
    skill name is an error reported against the second.
    """


@hookspec
def drapecell_register_driver_backends() -> list[Any]:
    """Return ``drapecell.core.driver_api.DriverBackend`` entries: a device kind (``cobot``,
    ``grid``, ``camera``), a backend name (``sim``, ``ur_rtde``…) and a factory.

    ``drapecell driver KIND --backend NAME`` looks the pair up here.
    """


@hookspec
def drapecell_register_tools() -> list[Any]:
    """Return tool specifications (``drapecell.core.tools.ToolSpec``: squeegee, roller, stamp,
    combined, suction grid), each with a unique ``name``.

    A spec is plain data: geometry, the TCP frame as a 4 × 4 pose in the flange frame, and its
    limits; contact tools are refused at construction if their limits exceed the collaborative
    caps in ``drapecell.core.limits``. Two plugins offering the same tool name is an error.
    """


@hookspec
def drapecell_register_feature_planners() -> list[Any]:
    """Return feature planners (``drapecell.api.FeaturePlanner``), one per tool kind (its ``tool_kind``
    is its name): which feature kinds that kind of face drapes and how it plans the strokes of one
    feature. ``auto_drape`` plans every feature the selector gives the mounted tool with the planner
    of the face's kind; a mounted tool whose kind has none is an error located at ``cell.tool``.
    Two plugins offering a planner for the same kind is an error.
    """


@hookspec
def drapecell_register_tool_selectors() -> list[Any]:
    """Return tool selectors (``drapecell.core.selection.ToolSelector``), each with a unique ``name``
    and ``select(features, tools, material) -> Selection``.

    ``select`` must be deterministic and do no I/O; it assigns a tool or ``human`` to every
    feature it is given and gives a reason (and the checks behind it) for every decision.
    """


@hookspec
def drapecell_register_predictors() -> list[Any]:
    """Return trained point-cloud motion predictors (``drapecell.core.learning.predictors.PredictorEntry``),
    each with a unique ``name``, a checkpoint and a JSON card saying how it was trained.

    Registering must not load the model (no torch import): ``entry.load()`` does that on demand.
    """


@hookspec
def drapecell_register_tool_scorers() -> list[Any]:
    """Return learned tool scorers (``drapecell.core.learning.tool_scorer.ToolScorerEntry``), each
    with a unique ``name``, offering ``tool_scores(region)`` (tool kind → score, summing to 1) and
    ``propose_motion(region)`` (the predicted expert motion) for a ``learning.regions.Region``.

    Selectors that weigh learning against the rules (``rules+predictor``) find them here. Like
    predictors, registering must not load a model (no torch import).
    """


# ---------------------------------------------------------------------------------------------
# events: following a run (implementations must return quickly and never raise on purpose)
# ---------------------------------------------------------------------------------------------


@hookspec
def drapecell_run_started(run_id: str, recipe: Any, run_dir: str) -> None:
    """A run has connected to its cell and is about to plan."""


@hookspec
def drapecell_step_started(run_id: str, index: int, skill: str) -> None:
    """Step ``index`` (0-based) starts executing."""


@hookspec
def drapecell_step_finished(run_id: str, index: int, skill: str, result: Any) -> None:
    """Step ``index`` ended; ``result`` is its ``StepResult``."""


@hookspec
def drapecell_run_finished(run_id: str, status: str, run_dir: str) -> None:
    """The run ended with ``status`` (``succeeded``, ``failed`` or ``aborted``); the cell is stopped."""
