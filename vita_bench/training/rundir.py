"""What may be trained into: a run directory that is new, empty, or recognizably this tool's.

A directory the user gave as ``--run-dir`` may hold their own files. Training writes ``config.json``,
``train_log.csv``, ``last.pt`` and ``best.pt`` there (and cuts the log past its checkpoint), so a
directory that is neither empty nor a run is refused before any work: a user's ``config.json`` or
log is never overwritten or merged into. A run is recognized by its ``last.pt`` (whose run identity
is checked where it is read) or by a ``config.json`` that names a run (``run_id`` and ``run``, as
:func:`vita_bench.training.log.write_config` writes it).
"""

from __future__ import annotations

import json
from pathlib import Path

from vita_bench.errors import UsageError

UNMARKED_NAMES = frozenset({"sweep-job.log", "progress.csv", "checkpoints"})
"""What this tool writes into a run directory before its marker exists: a sweep job's log, and an RL
run's SB3 learning curve and periodic checkpoints (``config.json`` / ``last.pt`` come later)."""


def _names_a_run(config: Path) -> bool:
    try:
        document = json.loads(config.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(document, dict) and isinstance(document.get("run_id"), str) and isinstance(document.get("run"), dict)


def check_run_directory(directory: str | Path) -> Path:
    """``directory`` if a run may be trained (or resumed) in it, else one UsageError naming what is foreign."""
    directory = Path(directory)
    if not directory.exists():
        return directory
    if not directory.is_dir():
        raise UsageError(f"run directory {directory} is a file, not a directory; give a new or empty --run-dir")
    if (directory / "last.pt").exists():
        return directory
    config = directory / "config.json"
    if config.exists():
        if _names_a_run(config):
            return directory
        raise UsageError(f"{directory} is not a vita-bench run directory: its config.json names no run (it was not "
                         "written by vita-bench) and would be overwritten; give a new or empty --run-dir")
    try:
        foreign = sorted(p.name for p in directory.iterdir() if not p.name.startswith(".") and p.name not in UNMARKED_NAMES)
    except OSError as exc:
        raise UsageError(f"cannot read run directory {directory}: {exc.strerror or exc}") from exc
    if foreign:
        shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise UsageError(f"{directory} is not a vita-bench run directory and is not empty (it holds {shown}); "
                         "give a new or empty --run-dir")
    return directory
