"""The entry-point group of policies, read in one place by discovery and by the card cache's fingerprint.

Torch-free (the card cache must stay so); a test that declares plugins patches :func:`declared` and
both see the same declarations.
"""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points

GROUP = "vita_bench.policies"


def declared() -> list[EntryPoint]:
    """The group's entry points, in the order the installed distributions give them."""
    return list(entry_points(group=GROUP))
