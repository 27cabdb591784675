"""The results store: ``results.csv`` (one row per evaluation) and its per-episode companion.

Appending holds an exclusive lock beside the store (several evaluations may append at once) and
rewrites each file atomically: the existing bytes unchanged, one new line at the end. A file
that is not a results store of this schema is refused and never rewritten.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write, check_writable, locked, remove_stale_temps
from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS, EpisodeRow, ResultRow

TEXT_COLUMNS = ("row_id", "run_id", "config_id", "protocol_id", "checkpoint_sha256", "demo_store", "overrides")
"""Read as text: a hex id of digits only (``0123456789``) or with one ``e`` (``12e4``) is not a number."""


def episodes_path(results: str | Path) -> Path:
    """``results/results.csv`` -> ``results/results_episodes.csv``."""
    results = Path(results)
    return results.with_name(f"{results.stem}_episodes.csv")


def _header(path: Path) -> list[str] | None:
    """The CSV header of ``path``; ``None`` for a missing or empty file."""
    if path.is_dir():
        raise UsageError(f"results store {path} is a directory; give a .csv file path")
    if not path.exists() or path.stat().st_size == 0:
        return None
    try:
        with path.open(newline="") as f:
            return next(csv.reader(f), None)
    except (UnicodeDecodeError, csv.Error, OSError) as exc:
        raise UsageError(f"results store {path} is unreadable ({type(exc).__name__}); it was left untouched") from exc


def _check_schema(path: Path, columns: Sequence[str]) -> None:
    """Refuse a file that exists and is not a store of ``columns``."""
    header = _header(path)
    if header is not None and header != list(columns):
        missing = [c for c in columns if c not in header]
        what = f"lacks the columns {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}" if missing \
            else "has other columns"
        raise UsageError(f"{path} is not a vita-bench results store of this version ({what}); it was left "
                         "untouched: give another --results file")


def check_store(path: str | Path, columns: Sequence[str] = RESULT_COLUMNS) -> Path:
    """Refuse, before any work, a path that is not (and cannot become) a store of ``columns``."""
    path = Path(path)
    _check_schema(path, columns)
    return check_writable(path)


def _append_lines(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    _check_schema(path, columns)  # atomic_write reports an unwritable path itself
    old = path.read_bytes() if path.exists() else b""
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(columns), lineterminator="\n")
    if not old:
        writer.writeheader()
    elif not old.endswith(b"\n"):
        text.write("\n")
    writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in rows)
    atomic_write(path, lambda tmp: tmp.write_bytes(old + text.getvalue().encode()))


def append_result(path: str | Path, row: ResultRow, episodes: Sequence[EpisodeRow] = ()) -> Path:
    """Append one evaluation (and its episodes) under the store's lock."""
    return append_rows(path, [row.to_dict()], [e.__dict__ for e in episodes])


def append_rows(path: str | Path, rows: Sequence[dict], episodes: Sequence[dict] = ()) -> Path:
    """Append result rows (and episode rows) given as column -> value mappings, e.g. the CSV text
    of another store's rows (a sweep job's); every row must have exactly this schema's columns."""
    path = Path(path)
    for what, columns, items in (("result", RESULT_COLUMNS, rows), ("episode", EPISODE_COLUMNS, episodes)):
        for item in items:
            if list(item) != list(columns):
                raise UsageError(f"a {what} row to append to {path} has other columns than this version's store")
    with locked(path):
        for target in (path, episodes_path(path)):  # every writer holds the lock: any temp file is a dead one's
            remove_stale_temps(target, older_than=float("inf"))
        if episodes:
            _append_lines(episodes_path(path), EPISODE_COLUMNS, episodes)
        _append_lines(path, RESULT_COLUMNS, rows)
    return path


def done_keys(path: str | Path) -> set[tuple[str, str]]:
    """The (run_id, protocol_id) pairs that have a row in the store."""
    frame = read_results(path)
    return set(zip(frame["run_id"].astype(str), frame["protocol_id"].astype(str)))


def read_results(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.exists():
        raise UsageError(f"results store {path} does not exist; run `vita-bench eval` first")
    _check_schema(path, RESULT_COLUMNS)  # reading needs no write access
    try:
        return pd.read_csv(path, dtype=dict.fromkeys(TEXT_COLUMNS, str))
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise UsageError(f"results store {path} is unreadable ({type(exc).__name__}); it was left untouched") from exc


def write_table(frame: pd.DataFrame, path: str | Path, fmt: str = "csv") -> Path:
    """A table (leaderboard, bench) as CSV, Markdown or LaTeX, written atomically."""
    render = {
        "csv": lambda: frame.to_csv(index=False),
        "md": lambda: frame.to_markdown(index=False) + "\n",
        "tex": lambda: frame.to_latex(index=False, float_format="%.3g", na_rep="-"),
    }
    if fmt not in render:
        raise UsageError(f"unknown table format {fmt!r}; valid: {', '.join(render)}")
    text = render[fmt]()
    return atomic_write(path, lambda tmp: tmp.write_text(text))
