"""The results store: one CSV row per evaluation, appended atomically."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import pandas as pd

from vita_bench.errors import UsageError


def read_results(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.exists():
        raise UsageError(f"results store {path} does not exist; run `vita-bench eval` first")
    try:
        return pd.read_csv(path)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise UsageError(f"results store {path} is unreadable ({type(exc).__name__}); it was left untouched") from exc


def write_csv_atomic(frame: pd.DataFrame, path: str | Path) -> Path:
    """Write beside ``path`` and rename over it, so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        frame.to_csv(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def append_result(path: str | Path, row: dict) -> Path:
    """Append one row; columns new to the store are added, old rows keep theirs empty."""
    path = Path(path)
    existing = read_results(path) if path.exists() else None
    new = pd.DataFrame([row])
    frame = new if existing is None else pd.concat([existing, new], ignore_index=True)
    return write_csv_atomic(frame, path)
