"""The results store: ``results.csv`` (one row per evaluation) and its per-episode companion.

Appending holds an exclusive lock beside the store (several evaluations may append at once) and
rewrites each file atomically: the existing bytes unchanged, one new line at the end. A file
that is not a results store of this schema is refused and never rewritten; so is a store with a
line that is not a whole row (cut by a crash or a full disk, or garbage): every reader and writer
names the line (:mod:`vita_bench.leaderboard.integrity`), and :func:`repair` keeps the whole rows.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pandas as pd

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write, check_writable, locked, remove_stale_temps
from vita_bench.leaderboard.integrity import check_body, scan
from vita_bench.leaderboard.schema import (
    EPISODE_COLUMNS,
    EPISODE_KINDS,
    RESULT_COLUMNS,
    RESULT_KINDS,
    EpisodeRow,
    ResultRow,
)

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
        with path.open("rb") as f:  # the first line only: a bad byte further down is named by its line
            first = f.readline()
        return next(csv.reader([first.decode("utf-8")]), None)
    except (UnicodeDecodeError, csv.Error, OSError) as exc:
        raise UsageError(f"results store {path} is unreadable ({type(exc).__name__}); it was left untouched") from exc


ADDED_COLUMNS = {"runtime": "eager", "action_steps": ""}
"""Columns added to the results schema since its first version, oldest first, with the CSV text an
older row means (``action_steps`` empty: the policy's own count): an older store is read as if it had
them, and ``results repair`` rewrites it with them."""


def _older_headers(columns: Sequence[str]) -> list[list[str]]:
    """The headers earlier versions wrote for ``columns``: without every added column, then with the
    oldest of them, and so on (none for a file that has no added column, as the episodes' has not)."""
    added = list(ADDED_COLUMNS)
    headers = [[c for c in columns if c not in added[k:]] for k in range(len(added))]
    return [h for h in headers if h != list(columns)]


def _check_schema(path: Path, columns: Sequence[str], kinds: dict, store: Path | None = None,
                  reading: bool = False) -> bool:
    """Refuse a file that exists and is not a store of ``columns`` holding whole rows only
    (``store``: the results store it belongs to, named in the repair hint). A store of an earlier
    version (without some of :data:`ADDED_COLUMNS`) is accepted when ``reading``; True then."""
    header = _header(path)
    if header is None:
        return False
    if header in _older_headers(columns):
        if not reading:
            added = ", ".join(c for c in columns if c not in header)
            raise UsageError(f"{path} was written by an earlier vita-bench (no {added} column), so this version "
                             f"does not append to it: `vita-bench results repair {store or path}` rewrites it in "
                             "this version's columns (it was left untouched)")
        check_body(path, header, {c: k for c, k in kinds.items() if c in header}, store or path)
        return True
    if header != list(columns):
        missing = [c for c in columns if c not in header]
        what = f"lacks the columns {', '.join(missing[:4])}{' ...' if len(missing) > 4 else ''}" if missing \
            else "has other columns"
        raise UsageError(f"{path} is not a vita-bench results store of this version ({what}); it was left "
                         "untouched: give another --results file")
    check_body(path, columns, kinds, store or path)
    return False


def _check_pair(path: Path) -> None:
    """Both files of the store ``path``: the results and their episodes."""
    _check_schema(path, RESULT_COLUMNS, RESULT_KINDS)
    _check_schema(episodes_path(path), EPISODE_COLUMNS, EPISODE_KINDS, path)


def check_store(path: str | Path) -> Path:
    """Refuse, before any work, a path that is not (and cannot become) a results store."""
    path = Path(path)
    _check_pair(path)
    return check_writable(path)


def _append_lines(path: Path, columns: Sequence[str], rows: Sequence[dict]) -> None:
    old = path.read_bytes() if path.exists() else b""  # checked whole by the caller, under the lock
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(columns), lineterminator="\n")
    if not old:
        writer.writeheader()
    writer.writerows({k: "" if v is None else v for k, v in row.items()} for row in rows)
    atomic_write(path, lambda tmp: tmp.write_bytes(old + text.getvalue().encode()))


def append_result(path: str | Path, row: ResultRow, episodes: Sequence[EpisodeRow] = ()) -> Path:
    """Append one evaluation (and its episodes) under the store's lock."""
    append_rows(path, [row.to_dict()], [e.__dict__ for e in episodes])
    return Path(path)


def append_rows(path: str | Path, rows: Sequence[dict], episodes: Sequence[dict] = (),
                unless_recorded: bool = False) -> bool:
    """Append result rows (and episode rows) given as column -> value mappings, e.g. the CSV text
    of another store's rows (a sweep job's); every row must have exactly this schema's columns.

    With ``unless_recorded``, nothing is appended when the store already holds a row of one of
    the rows' (run_id, protocol_id), decided under the lock (two sweeps sharing a cell). Returns
    whether the rows were appended.
    """
    path = Path(path)
    for what, columns, items in (("result", RESULT_COLUMNS, rows), ("episode", EPISODE_COLUMNS, episodes)):
        for item in items:
            if list(item) != list(columns):
                raise UsageError(f"a {what} row to append to {path} has other columns than this version's store")
    with locked(path):
        for target in (path, episodes_path(path)):  # every writer holds the lock: any temp file is a dead one's
            remove_stale_temps(target, older_than=float("inf"))
        _check_pair(path)  # under the lock: nothing is appended after a cut or garbage line
        if unless_recorded and path.exists():
            keys = {(str(row["run_id"]), str(row["protocol_id"])) for row in rows}
            if keys & done_keys(path):
                return False
        if episodes:
            _append_lines(episodes_path(path), EPISODE_COLUMNS, episodes)
        _append_lines(path, RESULT_COLUMNS, rows)
    return True


def done_keys(path: str | Path) -> set[tuple[str, str]]:
    """The (run_id, protocol_id) pairs that have a row in the store."""
    frame = read_results(path)
    return set(zip(frame["run_id"].astype(str), frame["protocol_id"].astype(str)))


def row_of(path: str | Path, key: tuple[str, str]) -> str:
    """The newest row id of the run and protocol ``key`` in the store, or ``""``."""
    path = Path(path)
    if not path.exists():
        return ""
    frame = read_results(path)
    mine = frame[(frame["run_id"].astype(str) == key[0]) & (frame["protocol_id"].astype(str) == key[1])]
    return str(mine["row_id"].iloc[-1]) if len(mine) else ""


def read_results(path: str | Path) -> pd.DataFrame:
    path = Path(path)
    if not path.exists():
        raise UsageError(f"results store {path} does not exist; run `vita-bench eval` first")
    older = _check_schema(path, RESULT_COLUMNS, RESULT_KINDS, reading=True)  # reading needs no write access
    try:
        frame = pd.read_csv(path, dtype=dict.fromkeys(TEXT_COLUMNS, str))
        if older:
            missing = {c: v if v else np.nan for c, v in ADDED_COLUMNS.items() if c not in frame}
            frame = frame.assign(**missing)[RESULT_COLUMNS]
        return frame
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


@dataclass
class Repair:
    kept: int
    """Whole rows kept, over both files."""
    moved: int
    """Records moved out (cut or garbage lines), over both files."""
    side_files: list[Path]
    upgraded: int = 0
    """Files rewritten from an earlier version's columns."""


def _side_file(path: Path) -> Path:
    stamp = datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    candidate, k = path.with_name(f"{path.name}.rejected-{stamp}"), 1
    while candidate.exists():
        candidate, k = path.with_name(f"{path.name}.rejected-{stamp}-{k}"), k + 1
    return candidate


def repair(path: str | Path) -> Repair:
    """Keep the whole rows of the store ``path`` (and of its episode file): each file with a cut or
    garbage line is rewritten atomically with its header and whole rows, and the other lines'
    bytes go, unchanged, to ``<file>.rejected-<UTC time>`` beside it (written first). A file that is
    not a results store is refused untouched, as by every other command."""
    path = Path(path)
    if not path.exists():
        raise UsageError(f"results store {path} does not exist")
    files = ((path, RESULT_COLUMNS, RESULT_KINDS), (episodes_path(path), EPISODE_COLUMNS, EPISODE_KINDS))
    for target, columns, _ in files:  # a foreign file is refused before a lock file is put beside it
        header = _header(target)
        if header is not None and header not in [list(columns), *_older_headers(columns)]:
            _check_schema(target, columns, {})  # the one "not a results store" line
    report = Repair(0, 0, [])
    with locked(path):
        for target, columns, kinds in files:
            header = _header(target)
            if header is None:
                continue
            found = scan(target.read_bytes(), header, {c: k for c, k in kinds.items() if c in header})
            report.kept += len(found.whole)
            if not found.bad and header == list(columns):
                continue
            if found.bad:
                side = _side_file(target)
                rejected = b"".join(bad.text for bad in found.bad)
                atomic_write(side, lambda tmp, data=rejected: tmp.write_bytes(data))
                report.moved += len(found.bad)
                report.side_files.append(side)
            rows = found.whole if header == list(columns) else _with_added_columns(found.whole, header, columns)
            body = (",".join(columns) + "\n").encode() + b"".join(rows)
            atomic_write(target, lambda tmp, data=body: tmp.write_bytes(data))
            report.upgraded += header != list(columns)
    return report


def _with_added_columns(lines: Sequence[bytes], header: list[str], columns: Sequence[str]) -> list[bytes]:
    """Whole rows of an older store, each field's text kept, with :data:`ADDED_COLUMNS` put in place."""
    out = []
    for line in lines:
        values = dict(zip(header, next(csv.reader([line.decode("utf-8")]))))
        text = io.StringIO()
        csv.writer(text, lineterminator="\n").writerow([values.get(c, ADDED_COLUMNS.get(c, "")) for c in columns])
        out.append(text.getvalue().encode())
    return out
