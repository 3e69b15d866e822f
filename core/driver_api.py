"""What a driver backend plugin offers: a device kind, a backend name and a factory.

A backend is the device-specific half of a driver (the sim arm, a UR over RTDE); the protocol
half (commands, checks, state streams, fail-safe stops) is shared, so every backend of a kind
behaves the same on the wire.

A backend's own settings (a robot's address, a servo gain, a scene file) are its *options*: a
pydantic model the backend declares (``BackendOptions``: unknown keys refused, units in the
field names, a description per field). The same model checks ``drapecell driver --option
key=value`` and a recipe's ``cell.drivers[i].options``, and ``drapecell driver --list`` shows it.
"""

from __future__ import annotations

import difflib
import json
import typing
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError
from pydantic_core import PydanticUndefined

from .errors import DrapecellError


class BackendOptions(BaseModel):
    """Base of a backend's options model: unknown keys are errors (a typo must not silently
    fall back to a default on a real machine), values are immutable once validated."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class DriverOptions:
    """What `drapecell driver` passes to a backend besides the bus; a backend uses what applies."""

    cell: str
    name: str
    robot: str = "ur10"
    initial_joints: list[float] | None = None  # [rad]
    safety_timeout_s: float | None = None
    rows: int | None = None  # grid tools: cups along y (None: the backend's default)
    cols: int | None = None  # grid tools: cups along x
    sim_speed: int = 1  # sim backends: simulated seconds per wall-clock second (control ticks per cycle)
    backend_options: Any = None  # the backend's validated BackendOptions (None: it declares none)


@dataclass(frozen=True)
class DriverBackend:
    """``serve(bus, options, stop_event)`` runs the driver until ``stop_event`` is set, then stops
    the device safely and returns; it raises DrapecellError for bad options."""

    kind: str  # cobot | grid | camera
    backend: str  # sim | ...
    serve: Callable[[Any, DriverOptions, Any], None]
    description: str = ""
    options: type[BackendOptions] | None = None  # its settings; None: it takes none

    @property
    def name(self) -> str:
        return f"{self.kind}/{self.backend}"

    def validate_options(self, raw: dict[str, Any]) -> BackendOptions | None:
        """The validated options (defaults filled in); raises pydantic's ValidationError, or
        DrapecellError when the backend takes no options but some were given."""
        if self.options is None:
            if raw:
                raise DrapecellError(f"{self.name} takes no options, got {', '.join(sorted(raw))}")
            return None
        return self.options.model_validate(raw)


@dataclass(frozen=True)
class OptionInfo:
    """One option as `drapecell driver --list` shows it."""

    name: str
    type: str
    default: str  # "required" when there is none
    doc: str


def describe_options(model: type[BackendOptions] | None) -> list[OptionInfo]:
    if model is None:
        return []
    rows = []
    for name, field in model.model_fields.items():
        if field.is_required():
            default = "required"
        elif field.default is PydanticUndefined:
            default = repr(field.get_default(call_default_factory=True))
        else:
            default = "none" if field.default is None else repr(field.default)
        rows.append(OptionInfo(name, _type_name(field.annotation), default, field.description or ""))
    return rows


def _type_name(annotation: Any) -> str:
    if isinstance(annotation, type) and typing.get_origin(annotation) is None:
        return annotation.__name__
    return str(annotation).replace("typing.", "").replace("pathlib.", "")


def parse_option_pairs(pairs: Iterable[str]) -> dict[str, Any]:
    """``key=value`` strings from the command line → a dict for the options model. A value
    starting with ``[`` or ``{`` is JSON (a list or mapping); any other stays a string, which
    pydantic converts to the field's type (``500`` → int, ``true`` → bool) or refuses."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key:
            raise DrapecellError(f"--option {pair!r}: expected key=value")
        if key in out:
            raise DrapecellError(f"--option {key}: given twice")
        if value.lstrip()[:1] in ("[", "{"):
            try:
                out[key] = json.loads(value)
            except json.JSONDecodeError as exc:
                raise DrapecellError(f"--option {key}: {value!r} is not valid JSON ({exc.msg})") from exc
        else:
            out[key] = value
    return out


def option_pairs(options: dict[str, Any]) -> list[str]:
    """The inverse of ``parse_option_pairs``: how the runtime hands a recipe's options to a
    driver process (``--option`` arguments)."""
    args = []
    for key, value in options.items():
        if isinstance(value, bool):
            text = "true" if value else "false"
        elif isinstance(value, (list, dict, tuple)):
            text = json.dumps(value)
        else:
            text = str(value)
        args += ["--option", f"{key}={text}"]
    return args


def option_error_lines(exc: ValidationError, model: type[BackendOptions], where: str = "--option") -> list[str]:
    """pydantic's errors as one line per bad option, naming it (and suggesting a near name)."""
    lines = []
    known = sorted(model.model_fields)
    for item in exc.errors():
        loc = [str(p) for p in item["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
        name = ".".join(loc) or "options"
        if item["type"] == "extra_forbidden":
            hint = difflib.get_close_matches(loc[-1], known, n=1)
            lines.append(
                f"{where} {name}: unknown option"
                + (f" (did you mean {hint[0]!r}?)" if hint else "")
                + f"; options: {', '.join(known) or 'none'}"
            )
        elif item["type"] == "missing":
            lines.append(f"{where} {name}: required")
        else:
            lines.append(f"{where} {name}: {item['msg'].removeprefix('Value error, ')}")
    return lines
