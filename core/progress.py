"""Planning progress: planners say how far they are; whoever plans listens.

A plan of a whole mould takes minutes, so the person watching must see it move: steps, features
(done / total), strokes planned so far, elapsed time and an estimate of what is left. Planners
call the three functions below (plain calls that cost nothing when nobody listens); the process
that plans installs a listener with :func:`tracking`, which receives a :class:`PlanProgress`
snapshot after every change (the console's progress bars, the run record's events, the planning
child process's reports to the runtime).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field


@dataclass
class PlanProgress:
    """Where planning stands. ``features`` is 0 until the step's planner says how many it has."""

    step: int = 0
    steps: int = 0
    skill: str = ""
    features: int = 0
    features_done: int = 0
    feature: str = ""  # the feature being planned
    strokes: int = 0  # strokes planned so far in this step
    strokes_total: int = 0  # strokes planned so far in every step
    started: float = field(default_factory=time.monotonic)
    step_started: float = field(default_factory=time.monotonic)

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self.started

    def eta_s(self) -> float | None:
        """Seconds left in this step from the features planned so far (None before the first is done)."""
        if not self.features or not self.features_done:
            return None
        spent = time.monotonic() - self.step_started
        return spent / self.features_done * (self.features - self.features_done)

    def as_dict(self) -> dict:
        d = {k: v for k, v in asdict(self).items() if k not in ("started", "step_started")}
        eta = self.eta_s()
        d.update(elapsed_s=round(self.elapsed_s, 2), eta_s=None if eta is None else round(eta, 1))
        return d


_current: PlanProgress | None = None
_listener: Callable[[PlanProgress], None] | None = None


@contextlib.contextmanager
def tracking(listener: Callable[[PlanProgress], None], steps: int) -> Iterator[PlanProgress]:
    """Report planning progress to ``listener`` while the block runs (one listener at a time)."""
    global _current, _listener
    previous = (_current, _listener)
    _current, _listener = PlanProgress(steps=steps), listener
    try:
        yield _current
    finally:
        _current, _listener = previous


def _changed() -> None:
    if _listener is not None and _current is not None:
        _listener(_current)


def step_started(index: int, skill: str) -> None:
    """The runtime's planning loop: step ``index`` begins (one feature until its planner says more)."""
    if _current is None:
        return
    _current.step, _current.skill = index, skill
    _current.features, _current.features_done, _current.feature, _current.strokes = 1, 0, "", 0
    _current.step_started = time.monotonic()
    _changed()


def features_planned(total: int) -> None:
    """A planner of several features (auto_drape) says how many it will plan in this step."""
    if _current is None:
        return
    _current.features, _current.features_done = max(int(total), 1), 0
    _changed()


def feature_started(feature_id: str) -> None:
    """The planner begins ``feature_id``; the feature before it (if any) is done, planned or not."""
    if _current is None:
        return
    if _current.feature:
        _current.features_done = min(_current.features_done + 1, _current.features)
    _current.feature = feature_id
    _changed()


def step_done() -> None:
    """The runtime's planning loop: the step's plan is complete (every feature done)."""
    if _current is None:
        return
    _current.features_done, _current.feature = _current.features, ""
    _changed()


def stroke_planned() -> None:
    """A stroke passed every check and joins the plan."""
    if _current is None:
        return
    _current.strokes += 1
    _current.strokes_total += 1
    _changed()


# --- execution and judging: plain {"step", "done", "total"} reports to one phase listener -----
_phase_listener: Callable[[str, dict], None] | None = None


@contextlib.contextmanager
def phases(listener: Callable[[str, dict], None]) -> Iterator[None]:
    """Send ``judging`` reports (and any other phase's) to ``listener(phase, data)`` while the block runs."""
    global _phase_listener
    previous, _phase_listener = _phase_listener, listener
    try:
        yield
    finally:
        _phase_listener = previous


def phase(name: str, done: int, total: int, **fields) -> None:
    if _phase_listener is not None:
        _phase_listener(name, {"done": int(done), "total": int(total), **fields})


def judged(done: int, total: int) -> None:
    """The executed motion's judgement has judged ``done`` of ``total`` strokes."""
    phase("judging", done, total)


# --- on the bus: the run's progress reports as RunProgress messages -----------------------------
def run_progress(run_id: str, phase: str, data: dict, seq: int = 0):
    """The ``RunProgress`` message (core/messages.py) of one progress report: a planning snapshot
    (:meth:`PlanProgress.as_dict`: features done / total) or an executing / judging report
    (``done``, ``total``), as the runtime writes it to ``events.jsonl`` as ``<phase>_progress``."""
    from .messages import RunProgress

    planning = phase == "planning"
    extra = {k: data.get(k) for k in ("steps", "strokes", "strokes_total", "elapsed_s", "eta_s")} if planning else {}
    return RunProgress(
        seq=seq,
        run_id=run_id,
        phase=phase,
        step=int(data.get("step", 0)),
        done=int(data.get("features_done" if planning else "done", 0)),
        total=int(data.get("features" if planning else "total", 0)),
        skill=str(data.get("skill", "")),
        feature=str(data.get("feature", "")),
        detail=str(data.get("detail", "")),
        **extra,
    )
