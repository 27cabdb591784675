"""The one parser of ``"HxW"`` image sizes (flags, config fields and library options all use it)."""

from __future__ import annotations


def parse_hxw(text: str, minimum: int = 1) -> tuple[int, int]:
    """``"240x320"`` (any letter case) -> ``(240, 320)``; ``ValueError`` unless both sides are whole
    numbers of at least ``minimum``. Callers turn the error into their own one line."""
    parts = str(text).lower().split("x")
    try:
        h, w = (int(v) for v in parts)
    except ValueError:
        raise ValueError(f"expected HxW, e.g. 240x320, got {text!r}") from None
    if h < minimum or w < minimum:
        raise ValueError(f"expected HxW with both sides >= {minimum}, e.g. 240x320, got {text!r}")
    return h, w
