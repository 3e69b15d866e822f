from __future__ import annotations

import pytest

from drapecell.core.plugins import PluginHost, PluginRecord
from drapecell.plugins import selector_rules, tools


@pytest.fixture(scope="session")
def host() -> PluginHost:
    """The built-in tools and selector, registered without relying on installed entry points."""
    h = PluginHost()
    for name, module in (("tools_builtin", tools), ("selector_rules", selector_rules)):
        h.register_module(name, module, PluginRecord(name, module.__name__, "drapecell", "test"))
    return h
