"""Time to success: the training time a run needed until a periodic evaluation first reached a rate.

A CPU user's question is not only "how good" but "how good after how long". ``train_log.csv``
records, at each row, the run's training time so far (``train_wall_s``, ``train_cpu_s``; periodic
evaluations excluded), so the first row whose ``eval_success`` reaches a threshold gives the
minutes it cost. A results row finds its run's log beside its checkpoint.
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from vita_bench.errors import UsageError

CLOCKS = {"cpu": "train_cpu_s", "wall": "train_wall_s"}


def parse_threshold(text: str) -> float:
    """``"0.5"`` or ``"50%"`` -> 0.5; refuses what is not a rate in (0, 1]."""
    raw = text.strip()
    try:
        value = float(raw[:-1]) / 100.0 if raw.endswith("%") else float(raw)
    except ValueError:
        value = math.nan
    if not 0.0 < value <= 1.0:
        raise UsageError(f"bad success threshold {text!r}: expected a rate in (0, 1] such as 0.5, or a percentage such as 50%")
    return value


def read_log(path: str | Path) -> pd.DataFrame | None:
    """A run's ``train_log.csv`` (a run directory or the file); ``None`` when there is none or it
    cannot be read as a table."""
    path = Path(path)
    if path.is_dir():
        path = path / "train_log.csv"
    try:
        return pd.read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError, pd.errors.ParserError):
        return None


def minutes_to(log: pd.DataFrame, threshold: float, clock: str = "cpu") -> float | None:
    """Training minutes (``clock``: ``cpu`` or ``wall``) at the first periodic evaluation whose
    success is at least ``threshold``; ``None`` if none reached it or the log has no clock."""
    column = CLOCKS[clock]
    if column not in log or "eval_success" not in log:
        return None
    success = pd.to_numeric(log["eval_success"], errors="coerce")
    seconds = pd.to_numeric(log[column], errors="coerce")
    reached = log.index[(success >= threshold - 1e-12) & seconds.notna()]
    return None if len(reached) == 0 else float(seconds[reached[0]]) / 60.0


def run_minutes(checkpoints: pd.Series, threshold: float, clock: str = "cpu") -> pd.Series:
    """For each results row's checkpoint path, :func:`minutes_to` of the log in its directory (NaN: not reached)."""
    def one(checkpoint) -> float:
        log = read_log(Path(str(checkpoint)).parent) if isinstance(checkpoint, str) and checkpoint else None
        minutes = None if log is None else minutes_to(log, threshold, clock)
        return math.nan if minutes is None else minutes

    return checkpoints.map(one).astype(float)


def metric_at(checkpoint, metric_name: str, step) -> float:
    """The periodic evaluation's ``metric_name`` (``eval_<name>`` in the log beside ``checkpoint``) at
    ``step``; NaN where the log, the column or the step is missing."""
    log = read_log(Path(checkpoint).parent) if isinstance(checkpoint, str) and checkpoint else None
    column = f"eval_{metric_name}"
    if log is None or not metric_name or column not in log or "step" not in log or pd.isna(step):
        return math.nan
    values = pd.to_numeric(log.loc[pd.to_numeric(log["step"], errors="coerce") == int(step), column], errors="coerce")
    values = values.dropna()
    return float(values.iloc[-1]) if len(values) else math.nan


def column_name(threshold: float, clock: str = "cpu") -> str:
    """``cpu_min_to_50pct``: the leaderboard column for ``threshold`` 0.5."""
    return f"{clock}_min_to_{round(threshold * 100):d}pct"
