"""The skill contract: Params, plan (pure), execute (through the cell), status and control.

A skill plans completely before anything moves: ``plan(ctx, params)`` reads only ``ctx`` and
returns a :class:`Plan`; ``execute(plan, cell, control)`` sends it and must leave the cell
stopped and consistent on every exit path. The lifecycle is enforced by :class:`StepStatus`, so
a skill cannot, say, report success for a step it never started.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from enum import Enum
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np
from pydantic import BaseModel, ConfigDict

from .motion.trajectory import Trajectory


class Status(str, Enum):
    PENDING = "pending"
    PLANNING = "planning"
    READY = "ready"
    RUNNING = "running"
    PAUSED = "paused"
    SUCCEEDED = "succeeded"
    FAILED = "failed"
    ABORTED = "aborted"


TERMINAL = {Status.SUCCEEDED, Status.FAILED, Status.ABORTED}
_ALLOWED = {
    Status.PENDING: {Status.PLANNING, Status.ABORTED},
    Status.PLANNING: {Status.READY, Status.FAILED, Status.ABORTED},
    Status.READY: {Status.RUNNING, Status.ABORTED},
    Status.RUNNING: {Status.PAUSED, Status.SUCCEEDED, Status.FAILED, Status.ABORTED},
    Status.PAUSED: {Status.RUNNING, Status.FAILED, Status.ABORTED},
}


class StepStatus:
    """pending → planning → ready → running ⇄ paused → succeeded | failed | aborted."""

    def __init__(self) -> None:
        self.value = Status.PENDING
        self.history: list[Status] = [Status.PENDING]

    def to(self, new: Status) -> None:
        if new not in _ALLOWED.get(self.value, set()):
            raise ValueError(f"illegal step transition {self.value.value} → {new.value}")
        self.value = new
        self.history.append(new)


class Params(BaseModel):
    """Base of every skill's parameters: unknown keys are errors (a typo must not be ignored)."""

    model_config = ConfigDict(extra="forbid")


class Control:
    """Pause / resume / abort requests for the running step, safe to call from any thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._paused = False
        self._abort_reason: str | None = None
        self.planning = False  # set by the runtime while it plans: nothing moves, an abort may cut planning short
        # the runtime follows running ⇄ paused (with why a pause came: a request, or the safety stop's reason)
        self.status_listener: Callable[..., None] = lambda status, reason="": None

    def pause(self) -> None:
        with self._lock:
            self._paused = True
            self._changed.notify_all()

    def resume(self) -> None:
        with self._lock:
            self._paused = False
            self._changed.notify_all()

    def abort(self, reason: str) -> None:
        with self._lock:
            if self._abort_reason is None:
                self._abort_reason = reason
            self._changed.notify_all()

    @property
    def pause_requested(self) -> bool:
        return self._paused

    @property
    def abort_reason(self) -> str | None:
        return self._abort_reason

    def wait_for_change(self, timeout_s: float) -> None:
        """Block until pause/resume/abort is called or ``timeout_s`` passes."""
        with self._lock:
            self._changed.wait(timeout_s)


@dataclass
class PlanContext:
    """Everything ``plan`` may read; it does no I/O.

    ``q_start`` is the arm's joint state when the step begins: the live state for the first
    step, the previous plan's end state for the others (all steps are planned before motion).
    """

    recipe: Any
    robot: Any  # RobotModel
    q_start: np.ndarray
    named_poses: dict[str, Any]
    dt: float
    step_index: int
    cobot: str  # the name of the arm driver this step drives
    mould: Any = None  # planning.MouldContext: mesh in the base frame, features() on demand; None without a mould
    tools: dict[str, Any] = field(default_factory=dict)  # tool specs offered by plugins, by name
    selectors: dict[str, Any] = field(default_factory=dict)  # tool selectors offered by plugins, by name
    material: Any = None  # materials.Material of the recipe's ply (a default fabric without one)
    feature_planners: dict[str, Any] = field(default_factory=dict)  # contact.planners.FeaturePlanner by tool kind


@dataclass
class CheckContext:
    """What a skill's ``check(params, ctx)`` may read before anything starts, so problems are
    reported as FILE:LINE:COL by ``drapecell validate`` (and before ``run`` starts a process).

    ``recipe`` is the validated recipe model (``recipe.cell``, ``recipe.mould``…), or, when some
    sections did not validate, an object whose invalid sections are None. ``tools``,
    ``selectors``, ``feature_planners`` and ``driver_backends`` are what the installed plugins
    offer, by name. ``mould()`` loads the mould (mesh in the robot's base frame) and
    ``features()`` extracts its features, each once, on first use; planning reuses them. Reading
    an attribute the context lacks reads the recipe's (``ctx.cell`` is ``ctx.recipe.cell``), so a
    check written for ``check(params, recipe)`` keeps working.
    """

    recipe: Any
    tools: dict[str, Any] = field(default_factory=dict)
    selectors: dict[str, Any] = field(default_factory=dict)
    feature_planners: dict[str, Any] = field(default_factory=dict)
    driver_backends: dict[str, Any] = field(default_factory=dict)
    load_mould: Callable[[], Any] = field(default=lambda: None, repr=False)
    _mould: Any = field(default=None, repr=False)
    _loaded: bool = field(default=False, repr=False)

    def mould(self) -> Any:
        """The recipe's mould (``planning.MouldContext``), or None without one (or when its section is invalid)."""
        if not self._loaded:
            self._mould, self._loaded = self.load_mould(), True
        return self._mould

    def features(self) -> Any:
        """The mould's features (``geometry.features.Features``), or None without a mould."""
        mould = self.mould()
        return None if mould is None else mould.features()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name == "recipe":
            raise AttributeError(name)
        return getattr(self.recipe, name)


@dataclass
class Plan:
    skill: str
    device: str  # the arm (cobot driver name) the trajectories are for
    trajectories: list[Trajectory]
    summary: str = ""
    tool_paths: list[np.ndarray] = field(default_factory=list)  # TCP reference paths in base (M × 3 or M × 4 × 4)
    metrics: dict[str, Any] = field(default_factory=dict)
    tool: str | None = None  # the tool whose TCP the trajectories carry (None: the bare flange)
    # per trajectory, the extra keyword arguments of validate_trajectory it must pass
    # (tcp_speed_limit, reference_path, path_tolerance, reference_samples …); [] = limits only
    validation: list[dict[str, Any]] = field(default_factory=list)
    # per trajectory, the flange→TCP transform (4 × 4) it was planned and must be validated at, for a
    # tool with several working faces (the combined tool); [] = the TCP of ``tool`` for every one
    tcps: list[np.ndarray] = field(default_factory=list)

    def tcp_of(self, k: int, tools: dict[str, Any]) -> np.ndarray:
        """The flange→TCP transform trajectory ``k`` carries."""
        if k < len(self.tcps):
            return np.asarray(self.tcps[k], dtype=float)
        if self.tool is None:
            return np.eye(4)
        return np.asarray(tools[self.tool].tcp_from_flange, dtype=float)

    def device_checks(self) -> list[dict[str, Any]]:
        """What the plan sends to devices beside its arm (a grid tool's strokes), checked as their
        drivers will check it: one {"device", "motion", "samples", "ok", "problem"} per motion; []
        for a plan that moves only its arm. ``drapecell plan`` reports them with the arm's."""
        return []

    def metrics_record(self) -> dict[str, Any]:
        """``metrics`` as plain JSON data (numpy scalars and arrays to numbers and lists), for the run record."""
        return plain(self.metrics)

    @property
    def q_end(self) -> np.ndarray | None:
        return self.trajectories[-1].q[-1].copy() if self.trajectories else None

    @property
    def duration(self) -> float:
        return float(sum(t.duration for t in self.trajectories))


def plain(value: Any) -> Any:
    """``value`` with numpy scalars/arrays, tuples and dataclass-free containers turned into JSON data."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (str, int, float, bool)):
        return value
    return str(value)


ParamsModel = Params  # the base class by another name: inside ``Skill`` the name ``Params`` is the attribute


@dataclass
class StepResult:
    status: Status
    reason: str = ""
    trajectories_done: int = 0
    duration_s: float = 0.0
    metrics: dict[str, Any] = field(default_factory=dict)


@runtime_checkable
class Skill(Protocol):
    """What a skill plugin offers. Optionally also ``check(params, ctx: CheckContext)`` returning
    ``[(loc, message)]`` for cross-references (named poses, feature ids, the mounted tool, the
    selector): ``loc`` is a tuple of keys within the step's params (``("features", 0)``), or, to
    point elsewhere in the recipe, a tuple starting with ``"/"`` (``("/", "cell", "tool")``), so
    ``drapecell validate`` locates each as FILE:LINE:COL."""

    name: ClassVar[str]
    Params: ClassVar[type[ParamsModel]]

    def plan(self, ctx: PlanContext, params: ParamsModel) -> Plan: ...

    def execute(self, plan: Plan, cell: Any, control: Control) -> StepResult: ...
