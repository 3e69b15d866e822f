"""The plugin host: loads entry points of the ``drapecell`` group, one by one, so that a broken
plugin is reported by name and the rest still load.

Autoload is on by default. ``DRAPECELL_DISABLE_PLUGIN_AUTOLOAD=1`` (or ``autoload: false`` in a
recipe's ``plugins`` section) turns it off; then only the plugins named in the allow-list
(``DRAPECELL_PLUGINS=a,b`` or ``plugins.allow``) load — what a production cell wants.
"""

from __future__ import annotations

import difflib
import importlib.metadata as md
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from . import hookspecs
from .errors import PluginError

AUTOLOAD_ENV = "DRAPECELL_DISABLE_PLUGIN_AUTOLOAD"
ALLOW_ENV = "DRAPECELL_PLUGINS"
REGISTER_PREFIX = "drapecell_register_"


@dataclass
class PluginRecord:
    """What `drapecell plugins` shows and the run record keeps for one plugin."""

    name: str
    module: str
    distribution: str
    version: str
    status: str = "loaded"  # loaded | failed | skipped
    error: str = ""
    kinds: list[str] = field(default_factory=list)  # skill, driver_backend, ...
    offers: list[str] = field(default_factory=list)  # the names it registered

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _known_hooks() -> list[str]:
    return [n for n in dir(hookspecs) if n.startswith("drapecell_")]


class PluginHost:
    """A pluggy manager plus the record of what loaded and what did not."""

    def __init__(self) -> None:
        self.pm = pluggy.PluginManager(hookspecs.PROJECT)
        self.pm.add_hookspecs(hookspecs)
        self.records: list[PluginRecord] = []
        self._offers: dict[str, dict[str, tuple[str, Any]]] = {}

    # --- loading ---------------------------------------------------------------------------
    def register_module(self, name: str, module: Any, record: PluginRecord) -> None:
        """Register one plugin object; unknown hooks and failing registration hooks reject it."""
        unknown = [
            attr for attr in dir(module) if attr.startswith("drapecell_") and callable(getattr(module, attr)) and attr not in _known_hooks()
        ]
        if unknown:
            hint = difflib.get_close_matches(unknown[0], _known_hooks(), n=1)
            raise PluginError(
                name,
                f"implements unknown hook {unknown[0]}" + (f" (did you mean {hint[0]}?)" if hint else ""),
            )
        try:
            self.pm.register(module, name=name)
        except (ValueError, pluggy.PluginValidationError) as exc:
            raise PluginError(name, f"does not register: {exc}") from exc
        try:
            for hook_name in _known_hooks():
                if not hook_name.startswith(REGISTER_PREFIX) or not hasattr(module, hook_name):
                    continue
                kind = hook_name[len(REGISTER_PREFIX) :].rstrip("s")
                offered = getattr(module, hook_name)() or []
                table = self._offers.setdefault(kind, {})
                for item in offered:
                    key = offer_key(item)
                    if key in table:
                        raise PluginError(name, f"offers {kind} {key!r}, already offered by plugin {table[key][0]!r}")
                    table[key] = (name, item)
                    record.offers.append(f"{kind}:{key}")
                record.kinds.append(kind)
            if any(hasattr(module, h) for h in _known_hooks() if not h.startswith(REGISTER_PREFIX)):
                record.kinds.append("recorder")  # follows runs through the event hooks
        except PluginError:
            self._forget(name)
            raise
        except Exception as exc:  # a plugin's own bug: report it by name, keep the host usable
            self._forget(name)
            raise PluginError(name, f"raised {type(exc).__name__} while registering: {exc}") from exc

    def _forget(self, name: str) -> None:
        plugin = self.pm.get_plugin(name)
        if plugin is not None:
            self.pm.unregister(plugin)
        for table in self._offers.values():
            for key in [k for k, (owner, _) in table.items() if owner == name]:
                del table[key]

    # --- what plugins offer ------------------------------------------------------------------
    def offered(self, kind: str) -> dict[str, Any]:
        """Everything of one kind (``skill``, ``driver_backend``…) by its name."""
        return {key: item for key, (_, item) in sorted(self._offers.get(kind, {}).items())}

    def owner(self, kind: str, key: str) -> str | None:
        entry = self._offers.get(kind, {}).get(key)
        return entry[0] if entry else None

    def skills(self) -> dict[str, Any]:
        return self.offered("skill")

    def driver_backends(self) -> dict[str, Any]:
        return self.offered("driver_backend")

    def failures(self) -> list[PluginRecord]:
        return [r for r in self.records if r.status == "failed"]

    def notify(self, hook_name: str, **kwargs: Any) -> list[str]:
        """Call an event hook on each plugin separately, so one raising never silences the others.

        Returns one line per plugin that raised, for the run's event log.
        """
        problems = []
        for impl in getattr(self.pm.hook, hook_name).get_hookimpls():
            func = impl.function
            accepted = {k: v for k, v in kwargs.items() if k in impl.argnames}
            try:
                func(**accepted)
            except Exception as exc:  # noqa: BLE001 - a recorder's bug must not stop the cell
                problems.append(f"plugin {impl.plugin_name!r} raised {type(exc).__name__} in {hook_name}: {exc}")
        return problems


def offer_key(item: Any) -> str:
    """The name an offered object is known by: its ``key`` if it has one, else its ``name``."""
    key = getattr(item, "key", None) or getattr(item, "name", None)
    if not isinstance(key, str) or not key:
        raise TypeError(f"offered object {item!r} has no string 'name'")
    return key


def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() in {"1", "true", "yes", "on"}


def load_plugins(
    *,
    autoload: bool | None = None,
    allow: Iterable[str] | None = None,
    entry_points: Iterable[md.EntryPoint] | None = None,
) -> PluginHost:
    """Load the ``drapecell`` entry points and return the host with a record for each.

    ``autoload`` and ``allow`` default to the environment (see the module docstring). Entry
    points can be passed in for tests, so loading is tested without installing anything.
    """
    if autoload is None:
        autoload = not _truthy(os.environ.get(AUTOLOAD_ENV))
    if allow is None:
        allow = [p.strip() for p in os.environ.get(ALLOW_ENV, "").split(",") if p.strip()]
    allow_set = set(allow)
    if entry_points is None:
        entry_points = md.entry_points(group=hookspecs.ENTRY_POINT_GROUP)
    host = PluginHost()
    seen: set[str] = set()
    for ep in sorted(entry_points, key=lambda e: e.name):
        if ep.name in seen:
            continue
        seen.add(ep.name)
        dist = getattr(ep, "dist", None)
        record = PluginRecord(
            name=ep.name,
            module=ep.value,
            distribution=dist.metadata["Name"] if dist is not None else "?",
            version=dist.version if dist is not None else "?",
        )
        host.records.append(record)
        if not autoload and ep.name not in allow_set:
            record.status = "skipped"
            record.error = "autoload is off and it is not in the allow-list"
            continue
        try:
            module = ep.load()
            host.register_module(ep.name, module, record)
        except PluginError as exc:
            record.status, record.error = "failed", str(exc)
        except Exception as exc:  # noqa: BLE001 - import errors of any kind are the plugin's
            record.status, record.error = "failed", f"plugin {ep.name!r}: import failed: {type(exc).__name__}: {exc}"
    missing = sorted(allow_set - seen)
    for name in missing:
        host.records.append(PluginRecord(name, "?", "?", "?", status="failed", error=f"plugin {name!r}: allowed but not installed"))
    return host
