"""Policy discovery through the entry-point group ``vita_bench.policies``.

Built-in policies are registered exactly like third-party ones, in ``pyproject.toml``:

    [project.entry-points."vita_bench.policies"]
    vita = "vita_bench.policies.vita:VITAPolicy"

The built-ins are the entry points of the ``vita-bench`` distribution itself. They keep their
names: a plugin that declares one of them is not loaded and is listed as broken under
``name@distribution``, as is a second plugin declaring a name another plugin already took.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from vita_bench.errors import PluginError, UsageError
from vita_bench.policies import group
from vita_bench.policies.base import Policy

GROUP = group.GROUP
BUILTIN_DISTRIBUTION = "vita-bench"


def _normalized(name: str) -> str:
    """A distribution name as packaging compares them (PEP 503): ``Vita_Bench`` is ``vita-bench``."""
    return re.sub(r"[-_.]+", "-", name).lower()


@dataclass
class PolicyEntry:
    name: str
    target: str
    """``module:attr`` as declared by the entry point."""
    distribution: str
    policy_class: type[Policy] | None = None
    error: str | None = None

    @property
    def builtin(self) -> bool:
        """Declared by vita-bench itself (``vita``, ``fm``, ``dp``, ``act``)."""
        return _normalized(self.distribution) == BUILTIN_DISTRIBUTION


def _check_policy_class(obj, name: str) -> type[Policy]:
    if not (isinstance(obj, type) and issubclass(obj, Policy)):
        raise PluginError(f"entry point {name!r} must name a vita_bench.policies.Policy subclass, got {obj!r}")
    if not hasattr(obj, "config_class"):
        raise PluginError(f"policy {name!r} has no config_class")
    return obj


def discover() -> dict[str, PolicyEntry]:
    """Every entry point of the group, loaded; a broken one keeps its error instead of raising.

    Built-ins come first and keep their names whatever a plugin declares; a clashing or duplicate
    plugin is recorded, unloaded, under ``name@distribution``.
    """
    declared = []
    for ep in group.declared():
        dist = getattr(ep, "dist", None)
        dist_name = getattr(dist, "name", None) or "?"
        declared.append((ep, dist_name, _normalized(dist_name) == BUILTIN_DISTRIBUTION))
    builtins = {ep.name for ep, _, builtin in declared if builtin}
    found: dict[str, PolicyEntry] = {}
    for ep, dist_name, builtin in sorted(declared, key=lambda d: (not d[2], d[0].name)):
        entry = PolicyEntry(ep.name, ep.value, dist_name)
        if not builtin and ep.name in builtins:
            entry.error = f"name clashes with the built-in policy {ep.name!r}"
        elif ep.name in found:
            entry.error = f"duplicate name (also declared by {found[ep.name].distribution})"
        if entry.error:
            key = f"{ep.name}@{dist_name}"
            n = 2
            while key in found:
                key, n = f"{ep.name}@{dist_name}#{n}", n + 1
            found[key] = entry
            continue
        try:
            entry.policy_class = _check_policy_class(ep.load(), ep.name)
        except Exception as exc:  # a plugin can fail in any way; report it, don't crash
            entry.error = f"{type(exc).__name__}: {exc}"
        found[ep.name] = entry
    return dict(sorted(found.items()))


def load_policy_class(name: str) -> type[Policy]:
    entries = discover()
    if name not in entries:
        valid = ", ".join(n for n, e in entries.items() if e.error is None)
        raise UsageError(f"unknown policy {name!r}; valid policies: {valid}")
    entry = entries[name]
    if entry.error:
        raise PluginError(f"policy {name!r} ({entry.target}) failed to load: {entry.error}")
    return entry.policy_class
