"""Progress bars: tqdm, redrawn rarely when the output is a log file rather than a terminal."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(*args, **kwargs) -> tqdm:
    if not sys.stderr.isatty():
        kwargs.setdefault("mininterval", 30.0)  # a CI log gets a line every 30 s, not every 0.1 s
    return tqdm(*args, **kwargs)
