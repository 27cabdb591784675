"""``argparse`` ``type=`` functions shared by the command line and its subcommand modules.

Kept free of other vita-bench imports so that any module adding arguments can use them without an
import cycle through :mod:`vita_bench.cli`.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable


def whole_number(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """A ``type=`` function accepting whole numbers in ``[minimum, maximum]``; argparse exits 2 otherwise."""
    wanted = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"expected a whole number {wanted}, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected a whole number {wanted}, got {value}")
        return value

    parse.__name__ = f"whole number {wanted}"  # what argparse names in its fallback message
    return parse


def image_size(text: str) -> str:
    """``HxW`` with both sides whole numbers >= 1 (e.g. ``240x320``); returned as ``"HxW"``."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW, e.g. 240x320, got {text!r}") from None
    if h < 1 or w < 1:
        raise argparse.ArgumentTypeError(f"expected HxW with both sides >= 1, e.g. 240x320, got {text!r}")
    return f"{h}x{w}"


def camera_list(text: str) -> str | tuple[str, ...]:
    """``all`` or comma-separated camera names (``zed_cam_left,wrist_cam_left``); the task checks the names."""
    if text.strip() == "all":
        return "all"
    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise argparse.ArgumentTypeError(f"expected all or comma-separated camera names, got {text!r}")
    return names
