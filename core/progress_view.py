"""Progress bars on the console for `drapecell plan` and `drapecell run`: planning (step, features
done / total, strokes planned so far, elapsed, ETA), execution (trajectories sent / total) and
judging the executed motion (strokes judged / total).

It draws on stderr with rich, only when stderr is a terminal; elsewhere (a log file, a test's
pipe) the same progress is in the run record's ``events.jsonl`` and nothing is drawn.
"""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn


class ConsoleProgress:
    """One bar per phase (planning, executing, judging), updated from progress dicts."""

    def __init__(self, console: Console | None = None) -> None:
        self.console = console or Console(stderr=True, highlight=False)
        self.enabled = self.console.is_terminal
        self._progress: Progress | None = None
        self._tasks: dict[str, Any] = {}

    def __enter__(self) -> "ConsoleProgress":
        if self.enabled:
            self._progress = Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TextColumn("{task.fields[detail]}"),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                console=self.console,
                transient=False,
            )
            self._progress.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None

    def _task(self, phase: str, description: str, total: int):
        assert self._progress is not None
        if phase not in self._tasks:
            self._tasks[phase] = self._progress.add_task(description, total=total, detail="")
        return self._tasks[phase]

    def __call__(self, phase: str, data: dict) -> None:
        """``phase`` is "planning" (a PlanProgress dict), "executing" or "judging" ({"done", "total", ...})."""
        if self._progress is None:
            return
        if phase == "planning":
            task = self._task(phase, "planning", max(int(data.get("features") or 1), 1))
            steps = data.get("steps") or 1
            feature = f" {data['feature']}" if data.get("feature") else ""
            self._progress.update(
                task,
                total=max(int(data.get("features") or 1), 1),
                completed=data.get("features_done", 0),
                description=f"planning step {data.get('step', 0) + 1}/{steps} ({data.get('skill', '')}) features",
                detail=f"{data.get('strokes_total', 0)} strokes{feature}",
            )
            return
        task = self._task(phase, phase, max(int(data.get("total") or 1), 1))
        self._progress.update(
            task,
            total=max(int(data.get("total") or 1), 1),
            completed=data.get("done", 0),
            description=f"{phase} step {data.get('step', 0) + 1}",
            detail=data.get("detail", ""),
        )
