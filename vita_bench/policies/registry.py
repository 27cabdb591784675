"""Policy discovery through the entry-point group ``vita_bench.policies``.

Built-in policies are registered exactly like third-party ones, in ``pyproject.toml``:

    [project.entry-points."vita_bench.policies"]
    vita = "vita_bench.policies.vita:VITAPolicy"
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import entry_points

from vita_bench.errors import PluginError, UsageError
from vita_bench.policies.base import Policy

GROUP = "vita_bench.policies"


@dataclass
class PolicyEntry:
    name: str
    target: str
    """``module:attr`` as declared by the entry point."""
    distribution: str
    policy_class: type[Policy] | None = None
    error: str | None = None


def _check_policy_class(obj, name: str) -> type[Policy]:
    if not (isinstance(obj, type) and issubclass(obj, Policy)):
        raise PluginError(f"entry point {name!r} must name a vita_bench.policies.Policy subclass, got {obj!r}")
    if not hasattr(obj, "config_class"):
        raise PluginError(f"policy {name!r} has no config_class")
    return obj


def discover() -> dict[str, PolicyEntry]:
    """Every entry point of the group, loaded; a broken one keeps its error instead of raising."""
    found: dict[str, PolicyEntry] = {}
    for ep in sorted(entry_points(group=GROUP), key=lambda e: e.name):
        dist = getattr(ep, "dist", None)
        entry = PolicyEntry(ep.name, ep.value, dist.name if dist else "?")
        if ep.name in found:
            entry.error = f"duplicate name (also declared by {found[ep.name].distribution})"
            found[f"{ep.name}@{entry.distribution}"] = entry
            continue
        try:
            entry.policy_class = _check_policy_class(ep.load(), ep.name)
        except Exception as exc:  # a plugin can fail in any way; report it, don't crash
            entry.error = f"{type(exc).__name__}: {exc}"
        found[ep.name] = entry
    return found


def load_policy_class(name: str) -> type[Policy]:
    entries = discover()
    if name not in entries:
        valid = ", ".join(n for n, e in entries.items() if e.error is None)
        raise UsageError(f"unknown policy {name!r}; valid policies: {valid}")
    entry = entries[name]
    if entry.error:
        raise PluginError(f"policy {name!r} ({entry.target}) failed to load: {entry.error}")
    return entry.policy_class
