"""Progress bars: tqdm on a terminal; in a log file, one line per update at a 30 s interval."""

from __future__ import annotations

import sys

from tqdm import tqdm


class _Lines:
    """A stream that turns tqdm's carriage-return redraws into separate lines (for log files)."""

    def __init__(self, stream):
        self.stream = stream

    def write(self, text: str) -> None:
        text = text.replace("\r", "")
        if text.strip():
            self.stream.write(text.rstrip("\n") + "\n")

    def flush(self) -> None:
        self.stream.flush()


def progress_bar(*args, **kwargs) -> tqdm:
    if not sys.stderr.isatty():
        kwargs.setdefault("mininterval", 30.0)  # a CI log gets a line every 30 s, not a redraw every 0.1 s
        kwargs.setdefault("file", _Lines(sys.stderr))
    return tqdm(*args, **kwargs)
