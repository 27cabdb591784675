"""What ``policies`` and the ``--help`` of train and eval show of each policy, without importing torch.

Loading a policy means importing its module, and with it torch: seconds on a busy machine, for a
listing that changes only when a plugin is installed, removed or edited. The listing (a
:class:`PolicyCard` per entry point) is therefore cached in ``$XDG_CACHE_HOME/vita-bench`` and
reused while its fingerprint holds: the declared entry points with their distributions' versions,
the size and mtime of every Python file of the packages they name, and the mtime of every
``sys.path`` folder (an install or removal beside them changes it). Anything else (an unreadable
or foreign cache file, a cache folder that cannot be written) falls back to loading every policy.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.policies import group

CARD_FORMAT = 1


@dataclass(frozen=True)
class PolicyCard:
    name: str
    target: str
    distribution: str
    error: str | None
    summary: str
    variants: tuple[str, ...]
    presets: tuple[str, ...]


def cache_path() -> Path:
    root = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(root) / "vita-bench" / "policy-cards.json"


def _package_files(top_level: str) -> list[Path]:
    """The .py files of a top-level package (or module), found without importing it."""
    spec = importlib.util.find_spec(top_level)
    if spec is None or spec.origin in (None, "built-in", "frozen"):
        return []
    origin = Path(spec.origin)
    if origin.name != "__init__.py":
        return [origin]
    return sorted(origin.parent.rglob("*.py"))


def fingerprint() -> str:
    """Changes whenever what loading the policies would show can have changed."""
    parts: list[str] = [sys.version, str(CARD_FORMAT)]
    packages = set()
    for ep in sorted(group.declared(), key=lambda e: (e.name, e.value)):
        dist = getattr(ep, "dist", None)
        parts.append(f"{ep.name}={ep.value} {getattr(dist, 'name', '?')} {getattr(dist, 'version', '?')}")
        packages.add(ep.value.split(":")[0].split(".")[0])
    for package in sorted(packages):
        for path in _package_files(package):
            stat = path.stat()
            parts.append(f"{path} {stat.st_size} {stat.st_mtime_ns}")
    for folder in sys.path:
        try:
            parts.append(f"{folder} {os.stat(folder or '.').st_mtime_ns}")
        except OSError:
            parts.append(f"{folder} -")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()


def _summary(policy_class) -> str:
    """The class docstring's first line, else its module's (the built-ins document the module)."""
    import inspect

    doc = policy_class.__doc__ if "__doc__" in vars(policy_class) else None
    doc = doc or getattr(inspect.getmodule(policy_class), "__doc__", None) or ""
    lines = doc.strip().splitlines()
    return lines[0] if lines else ""


def _load_cards() -> dict[str, PolicyCard]:
    from vita_bench.policies.registry import discover

    cards = {}
    for name, entry in discover().items():
        if entry.error:
            cards[name] = PolicyCard(name, entry.target, entry.distribution, entry.error, "", (), ())
            continue
        config = entry.policy_class.config_class
        cards[name] = PolicyCard(name, entry.target, entry.distribution, None, _summary(entry.policy_class),
                                 tuple(getattr(config, "variants", ())), tuple(sorted(getattr(config, "presets", {}))))
    return cards


def _read(path: Path, key: str) -> dict[str, PolicyCard] | None:
    try:
        data = json.loads(path.read_text())
        if data.get("fingerprint") != key:
            return None
        return {c["name"]: PolicyCard(**{**c, "variants": tuple(c["variants"]), "presets": tuple(c["presets"])})
                for c in data["cards"]}
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def policy_cards(use_cache: bool = True) -> dict[str, PolicyCard]:
    """Every registered policy's card, in name order; broken plugins carry their error."""
    path, key = cache_path(), fingerprint()
    if use_cache and (cached := _read(path, key)) is not None:
        return cached
    cards = _load_cards()
    payload = json.dumps({"fingerprint": key, "cards": [asdict(c) for c in cards.values()]}, indent=1)
    try:
        atomic_write(path, lambda tmp: tmp.write_text(payload))
    except (OSError, UsageError):  # a cache that cannot be written only costs the next call its speed
        pass
    return cards
