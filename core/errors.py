"""One exception base with structured subclasses.

The CLI prints ``str(error)`` of any :class:`DrapecellError` as one line and exits 2, so every
message must name the place (file:line:col, message key, field, path index) and, where it can,
the fix. Third-party exceptions are wrapped at the boundary with ``raise ... from``.
"""

from __future__ import annotations

from dataclasses import dataclass


class DrapecellError(Exception):
    """Base of every error a user can cause or fix."""


@dataclass(frozen=True)
class Problem:
    """One located problem in a file: 1-based line and column, as editors count."""

    file: str
    line: int
    col: int
    message: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}: {self.message}"


class RecipeError(DrapecellError):
    """A recipe (or cell config) that does not validate; carries every problem found, not just the first."""

    def __init__(self, problems: list[Problem]):
        self.problems = sorted(problems, key=lambda p: (p.file, p.line, p.col))
        super().__init__("\n".join(str(p) for p in self.problems))


class PluginError(DrapecellError):
    """A plugin that could not be loaded or misbehaved; names the plugin."""

    def __init__(self, plugin: str, message: str):
        self.plugin = plugin
        super().__init__(f"plugin {plugin!r}: {message}")


class PlanningError(DrapecellError):
    """A plan that cannot be made; names the step, and the path point where there is one."""

    def __init__(self, message: str, *, index: int | None = None, position: tuple[float, ...] | None = None):
        self.index = index
        self.position = position
        where = ""
        if index is not None:
            where = f" at path point {index}"
            if position is not None:
                where += " (" + ", ".join(f"{v:.4f}" for v in position) + ")"
        super().__init__(f"{message}{where}")


class MessageError(DrapecellError):
    """A wire message that does not decode or breaks the contract; names the message type and field."""


class BusError(DrapecellError):
    """The zenoh bus could not open, or a command got no acknowledgement."""


class DriverError(DrapecellError):
    """A driver that rejected a command, faulted, or vanished."""


class SafetyError(DrapecellError):
    """Motion refused or stopped for safety reasons (no heartbeat, protective stop)."""


class MeshError(DrapecellError):
    """A mould mesh that cannot be used (empty, non-manifold, wrong units); names the file."""


class RunAborted(DrapecellError):
    """The run was aborted (Ctrl-C, a dead driver, a stop); the cell was stopped."""


class Interrupted(DrapecellError):
    """Ctrl-C or SIGTERM while the runtime plans (nothing moves yet): raised from the signal handler
    so that minutes of planning end at once. Not a PlanningError: the planners' own retries (another
    holding, another tile) catch those and would carry on."""
