"""The one output rule: what a command may write over at a path the user named.

Every command that writes an output (``demos``, ``import``, ``export``, ``leaderboard``, ``plot``,
``bench``) claims its path here before any work, and only then writes it (atomically, through
:mod:`vita_bench.fileio`):

- nothing there, an empty file where a file goes or an empty directory where a directory goes: written;
- an output vita-bench made, recognized by its own mark (an episode store's attributes, the
  ``vita_bench`` attribute of an exported HDF5 file, ``meta/vita_bench.json`` of a LeRobot export,
  the header of a table, the metadata of a figure): replaced;
- anything else is refused in one :class:`~vita_bench.errors.UsageError` line and left untouched:
  a foreign file, a non-empty foreign directory, a directory where a file goes or a file where a
  directory goes, and a results store where a table goes.

Each recognizer reads only the first bytes or the metadata of what is there, so claiming is cheap.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from vita_bench.errors import UsageError

Recognizer = Callable[[Path], bool]
MARK = "vita-bench"
"""The word every figure's metadata carries (PNG ``Source``, SVG ``Description``)."""
_HEAD_BYTES = 16384
"""How much of a file a recognizer reads: a header line, a figure's metadata chunks."""


def _refuse(path: Path, flag: str, why: str) -> UsageError:
    return UsageError(f"{flag} {path} {why}; it was left untouched: remove it yourself or give another path")


def _is_store_header(path: Path) -> bool:
    from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS

    first = _head(path).split(b"\n", 1)[0].strip().decode("utf-8", "replace")
    return first in (",".join(RESULT_COLUMNS), ",".join(EPISODE_COLUMNS))


def claim_file(path: str | os.PathLike, what: str, ours: Recognizer, flag: str = "--out") -> Path:
    """Refuse, in one line, a ``path`` a file output ``what`` may not replace; return it otherwise."""
    path = Path(path)
    if path.is_dir():
        raise _refuse(path, flag, f"is a directory; {what} is a file, and a directory is never replaced by one")
    if not (path.exists() or path.is_symlink()):
        return path
    if not path.exists():
        raise _refuse(path, flag, "is a broken symbolic link")
    if not _head(path).strip():  # an empty file holds nothing to lose
        return path
    if _is_store_header(path):
        raise _refuse(path, flag, f"is a results store; {what} is never written over one")
    if not ours(path):
        raise _refuse(path, flag, f"exists and is not {what} written by vita-bench")
    return path


def claim_writable_file(path: str | os.PathLike, what: str, ours: Recognizer, flag: str = "--out") -> Path:
    """:func:`claim_file`, then :func:`vita_bench.fileio.check_writable`: all an output needs before work."""
    from vita_bench.fileio import check_writable

    return check_writable(claim_file(path, what, ours, flag))


def claim_writable_dir(path: str | os.PathLike, what: str, ours: Recognizer, flag: str = "--out") -> Path:
    """:func:`claim_dir`, then proof that a directory can be made beside it (its parent is created if needed)."""
    path = claim_dir(path, what, ours, flag)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    except OSError as exc:
        raise UsageError(f"cannot write {path}: directory {path.parent} is not writable "
                         f"({' '.join(str(exc.strerror or exc).split())})") from exc
    return path


def claim_dir(path: str | os.PathLike, what: str, ours: Recognizer, flag: str = "--out") -> Path:
    """Refuse, in one line, a ``path`` a directory output ``what`` may not replace; return it otherwise."""
    path = Path(path)
    if path.is_symlink() and not path.exists():
        raise _refuse(path, flag, "is a broken symbolic link")
    if path.exists() and not path.is_dir():
        raise _refuse(path, flag, f"is a file; {what} is a directory, and a file is never replaced by one")
    if path.is_dir() and _non_empty(path) and not ours(path):
        raise _refuse(path, flag, f"is a non-empty directory that is not {what} written by vita-bench")
    return path


def _non_empty(path: Path) -> bool:
    try:
        return next(os.scandir(path), None) is not None
    except OSError as exc:
        raise UsageError(f"cannot read {path}: {exc.strerror or exc}") from exc


def _head(path: Path) -> bytes:
    try:
        with open(path, "rb") as f:
            return f.read(_HEAD_BYTES)
    except OSError:
        return b""


# -- recognizers -------------------------------------------------------------------------------
def is_episode_store(path: Path) -> bool:
    """A zarr group whose attributes name a task and hold normalization stats: every store vita-bench
    writes (``demos``, ``import``), and nothing else (Diffusion Policy's replay buffers have neither)."""
    try:
        attrs = json.loads((path / ".zattrs").read_text())
    except (OSError, ValueError):
        return False
    return (path / ".zgroup").is_file() and isinstance(attrs, dict) and "task" in attrs and "stats" in attrs


def table_header(path: Path, fmt: str) -> list[str]:
    """The column names of a CSV, Markdown (pipe) or LaTeX (booktabs) table file; ``[]`` if it is none."""
    text = _head(path).decode("utf-8", "replace")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    if not lines:
        return []
    if fmt == "csv":
        return next(csv.reader(io.StringIO(lines[0])), [])
    if fmt == "md":
        return [c.strip() for c in lines[0].strip("|").split("|")] if lines[0].startswith("|") else []
    if fmt == "tex":
        if not lines[0].startswith("\\begin{tabular}"):
            return []
        row = next((line for line in lines[1:] if "&" in line), "")
        return [c.strip() for c in row.rstrip("\\").split("&")]
    raise ValueError(f"unknown table format {fmt!r}")


def table_with_columns(fmt: str, leading: Sequence[str]) -> Recognizer:
    """Recognizes a table vita-bench wrote: its header starts with ``leading`` (the table's fixed columns),
    or it is the empty table written for a store without rows (CSV and Markdown: an empty file)."""
    def ours(path: Path) -> bool:
        lines = [line.strip() for line in _head(path).decode("utf-8", "replace").splitlines() if line.strip()]
        return table_header(path, fmt)[:len(leading)] == list(leading) or (fmt == "tex" and lines == _EMPTY_TEX)
    return ours


_EMPTY_TEX = ["\\begin{tabular}{}", "\\toprule", "\\midrule", "\\bottomrule", "\\end{tabular}"]
"""The lines of an empty table in LaTeX (pandas' ``to_latex`` of a frame without columns)."""


def is_figure(path: Path) -> bool:
    """A PNG or SVG whose metadata carries :data:`MARK` (see :data:`FIGURE_METADATA`)."""
    head = _head(path)
    return (head.startswith(b"\x89PNG") or b"<svg" in head) and MARK.encode() in head


FIGURE_METADATA = {"png": {"Source": MARK}, "svg": {"Description": MARK}}
"""``savefig(metadata=...)`` per format: the mark :func:`is_figure` recognizes."""
