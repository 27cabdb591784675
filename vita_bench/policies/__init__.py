"""Policies: the interface, shared building blocks, and the built-in vita / fm / dp / act.

The names below load on first use, so that ``vita_bench.policies.cards`` (the listing that
``policies`` and ``--help`` print) is importable without torch."""

from __future__ import annotations

import importlib

_EXPORTS = {"Policy": "base", "PolicySpec": "base", "PolicyConfig": "config", "check_choice": "config",
            "check_nonnegative": "config", "check_positive": "config"}
__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"vita_bench.policies.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'vita_bench.policies' has no attribute {name!r}")
