"""Recipes: the YAML schema of a cell, its mould, the ply, safety settings and the steps.

Loading reports every problem at once as ``FILE:LINE:COL: message`` (editors jump to it): YAML
syntax, schema violations with the offending key's or value's position, misspelled keys with
a suggestion, unknown skills with the known ones, and each skill's own parameter checks.
Paths in a recipe are relative to the recipe file.
"""

from __future__ import annotations

import difflib
import hashlib
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from types import SimpleNamespace

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, field_validator, model_validator
from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.error import MarkedYAMLError, YAMLError

from .errors import DrapecellError, Problem, RecipeError
from .limits import COLLABORATIVE_TCP_SPEED_M_S, FREE_MOVE_TCP_SPEED_M_S, SAFETY_TIMEOUT_S
from .robot import KNOWN_ROBOTS, is_robot_file
from .safety.ssm import FLOORS as SSM_FLOORS

Loc = tuple[Any, ...]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class DriverSpec(Strict):
    kind: Literal["cobot", "grid", "camera"]
    name: str = Field(pattern=r"^[A-Za-z0-9_.-]+$")
    backend: str = "sim"
    options: dict[str, Any] = Field(default_factory=dict, description="the backend's own settings (drapecell driver --list)")


class PoseSpec(Strict):
    """A named pose: joint positions, or a TCP pose in the robot's ``base`` frame."""

    joints_deg: list[float] | None = Field(default=None, min_length=6, max_length=6, description="one per joint (six-axis arms)")
    position: list[float] | None = Field(default=None, description="TCP position in base [m]", min_length=3, max_length=3)
    rpy_deg: list[float] | None = Field(default=None, description="TCP roll, pitch, yaw about fixed x, y, z", min_length=3, max_length=3)

    @model_validator(mode="after")
    def one_kind(self) -> "PoseSpec":
        cartesian = self.position is not None or self.rpy_deg is not None
        if (self.joints_deg is None) == (not cartesian):
            raise ValueError("a pose needs either joints_deg, or position and rpy_deg")
        if cartesian and (self.position is None or self.rpy_deg is None):
            raise ValueError("a Cartesian pose needs both position and rpy_deg")
        return self


class CellSpec(Strict):
    id: str = Field(default="sim", pattern=r"^[A-Za-z0-9_.-]+$")
    robot: str = Field(
        default="ur10",
        description="a known robot (drapecell: ur3, ur5, ur10, ur3e, ur5e, ur10e), a URDF path relative to the recipe, or a package:// URL",
    )
    robot_calibration: Path | None = Field(
        default=None,
        description="the UR's factory calibration, relative to the recipe: "
        "calibration.conf from the controller, or the kinematics YAML of UR's ROS calibration tool",
    )
    drivers: list[DriverSpec] = Field(min_length=1)
    initial_joints_deg: list[float] | None = Field(default=None, min_length=6, max_length=6, description="where the sim arm starts")
    tool: str | None = Field(default=None, description="the tool mounted on the arm: a tool plugin's name (drapecell plugins)")
    sim_speed: int = Field(default=1, ge=1, le=20, description="simulated cell only: run the sim arm this many times faster than real time")
    poses: dict[str, PoseSpec] = Field(default_factory=dict)

    @field_validator("robot")
    @classmethod
    def known_robot(cls, robot: str) -> str:
        if robot not in KNOWN_ROBOTS and not is_robot_file(robot):
            raise ValueError(f"unknown robot {robot!r}; known robots: {', '.join(sorted(KNOWN_ROBOTS))} (or a URDF path / package:// URL)")
        return robot

    @field_validator("drivers")
    @classmethod
    def unique_drivers(cls, drivers: list[DriverSpec]) -> list[DriverSpec]:
        seen = set()
        for d in drivers:
            if (d.kind, d.name) in seen:
                raise ValueError(f"two {d.kind} drivers are named {d.name!r}")
            seen.add((d.kind, d.name))
        return drivers


class Placement(Strict):
    position: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)
    rpy_deg: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0], min_length=3, max_length=3)


class MouldSpec(Strict):
    mesh: Path = Field(description="STEP, IGES, STL, OBJ or PLY, relative to the recipe")
    units: Literal["m", "cm", "mm", "in"] = "m"
    pose: Placement = Field(default_factory=Placement, description="the mould frame in the robot's base frame")
    flip: bool = Field(default=False, description="drape the side opposite the file's normals")
    drape_side: str | list[float] | None = Field(
        default=None,
        description="a solid STEP/IGES is draped on the skin facing this way: +x, -x, +y, -y, +z, -z or [x, y, z] (file frame)",
    )
    drape_within_deg: float = Field(
        default=60.0,
        gt=0.0,
        lt=180.0,
        description="faces whose normals point within this angle of drape_side (and faces joined to them smoothly)",
    )

    @field_validator("drape_side")
    @classmethod
    def direction(cls, value: str | list[float] | None) -> str | list[float] | None:
        if value is not None:
            from .geometry.drape_side import parse_direction

            parse_direction(value)
        return value


class MaterialSpec(Strict):
    name: str
    locking_angle_deg: float = Field(gt=0.0, lt=90.0, description="shear angle past which the fabric wrinkles")


class PlySpec(Strict):
    outline: list[list[float]] = Field(min_length=3, description="polygon in the ply plane [m]")
    fibre_angle_deg: float = Field(ge=-90.0, le=90.0)
    material: MaterialSpec


class ScriptedPersonSpec(Strict):
    """A simulated person (and the detector that sees them) for trying the safety chain in sim."""

    path: list[list[float]] = Field(
        min_length=2, description="[[x, y], …] in the cell frame (the arm's base) [m]: walked in, then back out"
    )
    speed_m_s: float = Field(default=1.0, gt=0.0, le=2.5)
    start_after_s: float = Field(default=1.0, ge=0.0, description="after the arm first moves")
    dwell_s: float = Field(default=2.0, ge=0.0, description="how long they stand at the path's end")
    leave: bool = True


class SafetySpec(Strict):
    """Safety tuning a recipe may do: only tighter than the defaults, never looser (the floors
    are the defaults of core.safety.ssm.SsmParams and core.limits)."""

    heartbeat_timeout_s: float = Field(default=SAFETY_TIMEOUT_S, gt=0.0, le=SAFETY_TIMEOUT_S)
    free_move_tcp_speed_m_s: float = Field(default=FREE_MOVE_TCP_SPEED_M_S, gt=0.0, le=FREE_MOVE_TCP_SPEED_M_S)
    contact_tcp_speed_m_s: float = Field(default=COLLABORATIVE_TCP_SPEED_M_S, gt=0.0, le=COLLABORATIVE_TCP_SPEED_M_S)
    human_speed_m_s: float = Field(default=SSM_FLOORS.human_speed_m_s, ge=SSM_FLOORS.human_speed_m_s)
    reaction_time_s: float = Field(default=SSM_FLOORS.reaction_time_s, ge=SSM_FLOORS.reaction_time_s)
    intrusion_distance_m: float = Field(default=SSM_FLOORS.intrusion_distance_m, ge=SSM_FLOORS.intrusion_distance_m)
    sensor_uncertainty_m: float = Field(default=SSM_FLOORS.sensor_uncertainty_m, ge=SSM_FLOORS.sensor_uncertainty_m)
    robot_uncertainty_m: float = Field(default=SSM_FLOORS.robot_uncertainty_m, ge=SSM_FLOORS.robot_uncertainty_m)
    reduced_zone_margin_m: float = Field(default=SSM_FLOORS.reduced_zone_margin_m, ge=SSM_FLOORS.reduced_zone_margin_m)
    person_sources: list[str] = Field(default_factory=list, description="detector names (Humans.sensor) that must keep reporting")
    scripted_person: ScriptedPersonSpec | None = None

    def ssm_overrides(self) -> dict[str, float]:
        return {
            name: getattr(self, name)
            for name in (
                "human_speed_m_s",
                "reaction_time_s",
                "intrusion_distance_m",
                "sensor_uncertainty_m",
                "robot_uncertainty_m",
                "reduced_zone_margin_m",
            )
        }


class PluginsSpec(Strict):
    autoload: bool = True
    allow: list[str] = Field(default_factory=list)


class StepSpec(Strict):
    skill: str
    name: str | None = None
    cobot: str | None = Field(default=None, description="which arm; may be left out when the cell has one")
    params: dict[str, Any] = Field(default_factory=dict)


class RecipeModel(Strict):
    version: Literal[1] = 1
    name: str
    cell: CellSpec
    mould: MouldSpec | None = None
    ply: PlySpec | None = None
    safety: SafetySpec = Field(default_factory=SafetySpec)
    plugins: PluginsSpec = Field(default_factory=PluginsSpec)
    steps: list[StepSpec] = Field(min_length=1)


@dataclass
class Recipe:
    """A validated recipe: the model, its file, its text hash and each step's parsed params."""

    path: Path
    text: str
    model: RecipeModel
    step_params: list[BaseModel]
    mould_context: Any = None  # the mould as validation loaded it (features cached): planning reuses it

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()

    @property
    def base_dir(self) -> Path:
        return self.path.parent

    def resolve(self, relative: Path) -> Path:
        return (self.base_dir / relative).resolve()

    def cobot_for(self, index: int) -> str:
        step = self.model.steps[index]
        if step.cobot:
            return step.cobot
        return next(d.name for d in self.model.cell.drivers if d.kind == "cobot")


# ---------------------------------------------------------------------------------------------
# positions: loc tuples → (line, col) of keys and values, from ruamel's round-trip nodes
# ---------------------------------------------------------------------------------------------


MAX_RECIPE_NODES = 200_000  # far above any real recipe; a YAML alias bomb expands past it at once
MAX_RECIPE_DEPTH = 100  # nesting levels of mappings and lists (a recipe needs fewer than ten)


class _Budget:
    """How much of the document the plain-data copy may expand to: aliases share nodes, so a few
    lines (``b: [*a, *a, …]`` repeated) can stand for billions. (ruamel reads an alias inside its
    own anchor as null, so the copy meets no cycle.)"""

    def __init__(self, file: str) -> None:
        self.file, self.nodes = file, 0

    def enter(self, node: Any, at: tuple[int, int], depth: int) -> None:
        self.nodes += 1
        where = (self.file, at[0] + 1, at[1] + 1)
        if self.nodes > MAX_RECIPE_NODES:
            raise RecipeError(
                [Problem(*where, f"YAML: the document expands to more than {MAX_RECIPE_NODES} values (aliases repeating aliases?)")]
            )
        if depth > MAX_RECIPE_DEPTH:
            raise RecipeError([Problem(*where, f"YAML: nested more than {MAX_RECIPE_DEPTH} levels deep")])


def _positions(
    node: Any, loc: Loc, keys: dict[Loc, tuple[int, int]], values: dict[Loc, tuple[int, int]], budget: _Budget, at: tuple[int, int] = (0, 0)
) -> Any:
    """Plain Python data from ``node``, recording 0-based positions of every key and value."""
    budget.enter(node, at, len(loc))
    if isinstance(node, CommentedMap):
        out = {}
        for k in node:
            here = (*loc, k)
            keys[here] = tuple(node.lc.key(k))
            values[here] = tuple(node.lc.value(k))
            out[k] = _positions(node[k], here, keys, values, budget, values[here])
        return out
    if isinstance(node, CommentedSeq):
        out = []
        for i, item in enumerate(node):
            here = (*loc, i)
            keys[here] = values[here] = tuple(node.lc.item(i))
            out.append(_positions(item, here, keys, values, budget, values[here]))
        return out
    return node


def _line_col(text: str | bytes, offset: int) -> tuple[int, int]:
    """1-based line and column of character (or byte) ``offset``."""
    offset = max(0, min(offset, len(text)))
    newline = "\n" if isinstance(text, str) else b"\n"
    line = text.count(newline, 0, offset) + 1
    return line, offset - (text.rfind(newline, 0, offset) + 1) + 1


def read_yaml_text(path: Path, shown: str) -> str:
    """The file as UTF-8 text; RecipeError at the first byte that is not UTF-8 (or when unreadable)."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise RecipeError([Problem(shown, 1, 1, f"cannot read recipe: {exc.strerror or exc}")]) from exc
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line, col = _line_col(raw, exc.start)
        raise RecipeError(
            [Problem(shown, line, col, f"not UTF-8 text: byte 0x{raw[exc.start]:02x} ({exc.reason}); save the recipe as UTF-8")]
        ) from exc


def _deep_nesting_at(text: str, limit: int) -> int:
    """Offset where flow brackets first nest deeper than ``limit`` (0 when they never do)."""
    depth = 0
    for i, c in enumerate(text):
        if c in "[{":
            depth += 1
            if depth > limit:
                return i
        elif c in "]}":
            depth = max(0, depth - 1)
    return 0


def parse_yaml(text: str, shown: str) -> Any:
    """ruamel's round-trip tree of ``text``; whatever the YAML reader refuses — bad syntax, control
    characters, nesting deeper than it can recurse — is one located RecipeError, never a traceback."""
    try:
        return YAML(typ="rt").load(text)
    except MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        raise RecipeError([Problem(shown, line, col, f"YAML: {exc.problem or exc.context}")]) from exc
    except YAMLError as exc:  # the reader's: a character YAML does not allow (NUL, other controls)
        position = getattr(exc, "position", None)
        line, col = _line_col(text, position) if isinstance(position, int) else (1, 1)
        character = getattr(exc, "character", None)
        what = (
            f"character {character!r} (#x{ord(character):04x}) is not allowed in YAML"
            if isinstance(character, str) and len(character) == 1
            else str(exc).splitlines()[0]
        )
        raise RecipeError([Problem(shown, line, col, f"YAML: {what}")]) from exc
    except RecursionError as exc:
        line, col = _line_col(text, _deep_nesting_at(text, MAX_RECIPE_DEPTH))
        raise RecipeError([Problem(shown, line, col, "YAML: nested too deeply to read")]) from exc


class _Locator:
    def __init__(self, file: str, keys: dict, values: dict) -> None:
        self.file, self.keys, self.values = file, keys, values

    def problem(self, loc: Loc, message: str, *, at_key: bool = False) -> Problem:
        table = self.keys if at_key else self.values
        probe = tuple(loc)
        while probe and probe not in table:  # missing fields: point at the nearest parent that exists
            probe = probe[:-1]
        line, col = table.get(probe, (0, 0))
        return Problem(self.file, line + 1, col + 1, message)


def dotted(loc: Loc) -> str:
    """A recipe location written one way everywhere: ``steps[0].params.features[1]``."""
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out or "recipe"


def _unwrap(annotation: Any) -> list[Any]:
    """The member types of an Optional/Union annotation (or the annotation itself)."""
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(annotation) if a is not type(None)]
    return [annotation]


def _model_at(model: type[BaseModel], loc: Loc) -> type[BaseModel] | None:
    """The pydantic model that owns the mapping at ``loc`` (to suggest its field names)."""
    current: Any = model
    for part in loc:
        nxt = None
        for candidate in _unwrap(current):
            origin = typing.get_origin(candidate)
            if isinstance(candidate, type) and issubclass(candidate, BaseModel) and isinstance(part, str):
                field = candidate.model_fields.get(part)
                nxt = field.annotation if field else None
            elif origin is list and isinstance(part, int):
                nxt = typing.get_args(candidate)[0]
            elif origin is dict and isinstance(part, str):
                nxt = typing.get_args(candidate)[1]
            if nxt is not None:
                break
        if nxt is None:
            return None
        current = nxt
    for candidate in _unwrap(current):
        if isinstance(candidate, type) and issubclass(candidate, BaseModel):
            return candidate
    return None


def schema_problems(error: ValidationError, model: type[BaseModel], locator: _Locator, prefix: Loc = ()) -> list[Problem]:
    """Turn pydantic's errors into located, human problems (unknown keys get a suggestion)."""
    problems = []
    for item in error.errors():
        loc = tuple(p for p in item["loc"] if not (isinstance(p, str) and p.startswith("function-")))
        full = (*prefix, *loc)
        if item["type"] == "extra_forbidden":
            owner = _model_at(model, loc[:-1])
            known = sorted(owner.model_fields) if owner else []
            hint = difflib.get_close_matches(str(loc[-1]), known, n=1)
            suggestion = f" (did you mean {hint[0]!r}?)" if hint else (f"; known keys: {', '.join(known)}" if known else "")
            problems.append(locator.problem(full, f"unknown key {loc[-1]!r}{suggestion}", at_key=True))
        elif item["type"] == "missing":
            problems.append(
                locator.problem(full[:-1], f"missing required key {loc[-1]!r}" + (f" in {dotted(full[:-1])}" if full[:-1] else ""))
            )
        else:
            message = item["msg"].removeprefix("Value error, ")
            field = dotted(full)
            problems.append(locator.problem(full, f"{field}: {message}"))
    return problems


# ---------------------------------------------------------------------------------------------
# loading
# ---------------------------------------------------------------------------------------------


def load_recipe(path: str | Path, skills: dict[str, Any] | None = None, host: Any = None, backends: dict[str, Any] | None = None) -> Recipe:
    """Parse and validate a recipe file; raises RecipeError with every problem found.

    ``skills`` maps skill names to skill objects (from the plugin host); when given, each step's
    skill must exist and its params must validate against the skill's ``Params``. ``backends``
    maps ``kind/backend`` to driver backends; when given, each driver's backend must exist and
    its ``options`` validate against the backend's options model. With the plugin ``host``
    (``skills`` and ``backends`` then default to its own), what the recipe names from plugins is
    checked too (``cell.tool``) and every skill's ``check`` gets a
    :class:`drapecell.core.skill.CheckContext` with the tools, selectors, feature planners and the
    mould (loaded, and its features extracted, only if a check asks; planning reuses them).
    """
    if host is not None and skills is None:
        skills = host.skills()
    if host is not None and backends is None:
        backends = host.driver_backends()
    path = Path(path)
    shown = str(path)
    text = read_yaml_text(path, shown)
    tree = parse_yaml(text, shown)
    if not isinstance(tree, CommentedMap):
        raise RecipeError([Problem(shown, 1, 1, "a recipe must be a YAML mapping (name, cell, steps, …)")])
    keys: dict[Loc, tuple[int, int]] = {}
    values: dict[Loc, tuple[int, int]] = {}
    data = _positions(tree, (), keys, values, _Budget(shown))
    locator = _Locator(shown, keys, values)
    problems: list[Problem] = []
    try:
        model = RecipeModel.model_validate(data)
        sections: Any = model
    except ValidationError as exc:
        problems += schema_problems(exc, RecipeModel, locator)
        model = None
        sections = _valid_sections(data)  # so the checks below still report what they can
    problems += _semantic_problems(sections, path, locator)
    mould_ok = not any(p.message.startswith("mould.") for p in problems)
    if model is not None and not problems:
        problems += _resolve_robot(model.cell, path, locator)
    check_ctx = _check_context(sections, path, host, mould_ok)
    if host is not None:
        problems += _registry_problems(sections, check_ctx, locator)
    step_params: list[BaseModel] = []
    raw_steps = data.get("steps") if isinstance(data.get("steps"), list) else []
    problems += _step_problems(raw_steps, skills, locator, check_ctx, step_params, host)
    problems += _driver_problems(data, backends, locator)
    if problems:
        raise RecipeError(problems)
    return Recipe(path.resolve(), text, model, step_params, check_ctx._mould)


class MouldUnreadable(Exception):
    """The mould a check asked for could not be loaded: reported at ``mould.mesh``, not against the plugin."""


def _check_context(sections: Any, path: Path, host: Any, mould_ok: bool) -> Any:
    from .errors import DrapecellError
    from .skill import CheckContext

    def load() -> Any:
        if not mould_ok or getattr(sections, "mould", None) is None:
            return None
        from .planning import mould_from_spec

        try:
            return mould_from_spec(sections.mould, path.resolve().parent)
        except DrapecellError as exc:
            raise MouldUnreadable(str(exc)) from exc

    offered = (lambda kind: host.offered(kind)) if host is not None else (lambda kind: {})
    return CheckContext(sections, offered("tool"), offered("tool_selector"), offered("feature_planner"), offered("driver_backend"), load)


def _registry_problems(recipe: Any, ctx: Any, locator: _Locator) -> list[Problem]:
    """What the recipe names from plugins must be installed: the mounted tool (driver backends: ``_driver_problems``)."""
    problems = []
    cell = recipe.cell
    if cell is None:
        return problems
    if cell.tool is not None and cell.tool not in ctx.tools:
        hint = difflib.get_close_matches(cell.tool, list(ctx.tools), n=1)
        problems.append(
            locator.problem(
                ("cell", "tool"),
                f"cell.tool: no tool {cell.tool!r} is offered by any tool plugin"
                + (f" (did you mean {hint[0]!r}?)" if hint else "")
                + f"; tools: {', '.join(sorted(ctx.tools)) or 'none'}",
            )
        )
    return problems


def _valid_sections(data: dict) -> SimpleNamespace:
    """Each top-level section that validates on its own (None for the others)."""
    out = {}
    for name, field in RecipeModel.model_fields.items():
        value = None
        if name in data and name != "steps":
            try:
                value = TypeAdapter(field.annotation).validate_python(data[name])
            except ValidationError:
                value = None
        out[name] = value
    steps = []
    for raw in data.get("steps") or []:
        try:
            steps.append(StepSpec.model_validate(raw))
        except ValidationError:
            steps.append(None)
    out["steps"] = steps
    return SimpleNamespace(**out)


def _semantic_problems(recipe: Any, path: Path, locator: _Locator) -> list[Problem]:
    """Cross-field checks; ``recipe`` is the model or the sections that validated (others None)."""
    problems = []
    cell = recipe.cell
    if recipe.mould is not None:
        mesh = path.parent / recipe.mould.mesh
        if not mesh.is_file():
            problems.append(locator.problem(("mould", "mesh"), f"mould.mesh: no file {mesh} (paths are relative to the recipe)"))
        elif mesh.suffix.lower() not in {".stl", ".obj", ".ply", ".step", ".stp", ".iges", ".igs"}:
            problems.append(locator.problem(("mould", "mesh"), f"mould.mesh: {mesh.name} is not STEP, IGES, STL, OBJ or PLY"))
    if cell is not None:
        cobots = [d.name for d in cell.drivers if d.kind == "cobot"]
        for i, step in enumerate(recipe.steps):
            if step is None:
                continue
            if step.cobot is not None and step.cobot not in cobots:
                problems.append(
                    locator.problem(
                        ("steps", i, "cobot"),
                        f"steps[{i}].cobot: no cobot driver named {step.cobot!r}; cobots: {', '.join(cobots) or 'none'}",
                    )
                )
            elif step.cobot is None and len(cobots) != 1:
                problems.append(
                    locator.problem(("steps", i), f"steps[{i}]: the cell has {len(cobots)} cobots; say which one with 'cobot:'")
                )
    if recipe.ply is not None:
        for j, point in enumerate(recipe.ply.outline):
            if len(point) != 2:
                problems.append(locator.problem(("ply", "outline", j), f"ply.outline[{j}]: a point is [x, y] in metres, got {point}"))
    return problems


def _resolve_robot(cell: CellSpec, path: Path, locator: _Locator) -> list[Problem]:
    """Make ``cell.robot`` what every process can load as it is: a URDF path relative to the
    recipe becomes absolute, and a factory calibration turns the named UR into its calibrated URDF."""
    from .robot import robot_urdf
    from .ur_description import UR_MODELS

    robot = cell.robot
    if is_robot_file(robot) and not robot.startswith("package://"):
        robot = str((path.parent / Path(robot).expanduser()).resolve())
    try:
        robot_urdf(robot)
    except DrapecellError as exc:
        return [locator.problem(("cell", "robot"), f"cell.robot: {exc}")]
    if cell.robot_calibration is not None:
        calibration = (path.parent / cell.robot_calibration).resolve()
        if robot not in UR_MODELS:
            return [
                locator.problem(
                    ("cell", "robot_calibration"),
                    f"cell.robot_calibration: applies to a UR model by name ({', '.join(sorted(UR_MODELS))}), not {cell.robot!r}",
                )
            ]
        if not calibration.is_file():
            return [
                locator.problem(
                    ("cell", "robot_calibration"), f"cell.robot_calibration: no file {calibration} (paths are relative to the recipe)"
                )
            ]
        try:
            from .robot import calibrated_robot

            robot = str(calibrated_robot(robot, calibration))
        except DrapecellError as exc:
            return [locator.problem(("cell", "robot_calibration"), f"cell.robot_calibration: {exc}")]
    cell.robot = robot
    return []


def _driver_problems(data: dict, backends: dict[str, Any] | None, locator: _Locator) -> list[Problem]:
    """Each driver entry's backend must be installed and its options validate against the
    backend's own model (the one `drapecell driver --option` uses)."""
    cell = data.get("cell")
    drivers = cell.get("drivers") if isinstance(cell, dict) else None
    if backends is None or not isinstance(drivers, list):
        return []
    problems = []
    for i, entry in enumerate(drivers):
        if not isinstance(entry, dict) or not isinstance(entry.get("kind"), str):
            continue
        backend_name = entry.get("backend", "sim")
        options = entry.get("options") or {}
        if not isinstance(backend_name, str) or not isinstance(options, dict):
            continue  # the schema already reported it
        where = ("cell", "drivers", i)
        backend = backends.get(f"{entry['kind']}/{backend_name}")
        if backend is None:
            known = ", ".join(sorted(b.split("/", 1)[1] for b in backends if b.startswith(f"{entry['kind']}/"))) or "none"
            problems.append(
                locator.problem(
                    (*where, "backend"),
                    f"cell.drivers[{i}].backend: no {entry['kind']} driver backend "
                    f"{backend_name!r} is installed; {entry['kind']} backends: {known}",
                )
            )
            continue
        if backend.options is None:
            if options:
                problems.append(locator.problem((*where, "options"), f"cell.drivers[{i}].options: {backend.name} takes no options"))
            continue
        try:
            backend.options.model_validate(options)
        except ValidationError as exc:
            problems += schema_problems(exc, backend.options, locator, prefix=(*where, "options"))
    return problems


def _step_problems(
    steps: list, skills: dict[str, Any] | None, locator: _Locator, ctx: Any, out_params: list | None = None, host: Any = None
) -> list[Problem]:
    """Each step's skill must exist and its params validate; then the skill's own ``check`` runs
    (given the recipe, or the sections of it that validated) when the cell section is valid."""
    if skills is None:
        return []
    problems = []
    for i, step in enumerate(steps):
        if not isinstance(step, dict) or not isinstance(step.get("skill"), str):
            continue
        name = step["skill"]
        skill = skills.get(name)
        if skill is None:
            hint = difflib.get_close_matches(name, list(skills), n=1)
            problems.append(
                locator.problem(
                    ("steps", i, "skill"),
                    f"unknown skill {name!r}"
                    + (f" (did you mean {hint[0]!r}?)" if hint else "")
                    + f"; known skills: {', '.join(sorted(skills)) or 'none'}",
                )
            )
            continue
        raw = step.get("params") or {}
        if not isinstance(raw, dict):
            continue  # the schema already reported it
        try:
            params = skill.Params.model_validate(raw)
        except ValidationError as exc:
            problems += schema_problems(exc, skill.Params, locator, prefix=("steps", i, "params"))
            continue
        check = getattr(skill, "check", None)
        if check is not None and ctx.recipe.cell is not None:
            try:
                found = list(check(params, ctx))
            except MouldUnreadable as exc:
                problem = locator.problem(("mould", "mesh"), f"mould.mesh: {exc}")
                if problem not in problems:
                    problems.append(problem)
                found = []
            except Exception as exc:  # a plugin's own bug: name it, keep validating the rest
                owner = host.owner("skill", name) if host is not None else None
                problems.append(
                    locator.problem(
                        ("steps", i, "skill"),
                        f"steps[{i}].skill: plugin {owner or name!r} raised {type(exc).__name__} in the check of skill {name!r}: {exc}",
                    )
                )
                found = []
            for loc, message in found:
                loc = tuple(loc)
                full = loc[1:] if loc[:1] == ("/",) else ("steps", i, "params", *loc)
                problems.append(locator.problem(full, f"{dotted(full)}: {message}"))
        if out_params is not None:
            out_params.append(params)
    return problems
