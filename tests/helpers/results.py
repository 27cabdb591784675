"""Results stores for the tests: valid rows of every column's kind, written by the store's own appender."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from vita_bench.leaderboard.results import append_result
from vita_bench.leaderboard.schema import EpisodeRow, ResultRow


def dummy_row(i: int, **changes) -> ResultRow:
    """A valid row whose every field is made from ``i`` (so rows differ), with ``changes`` applied."""
    values = {}
    for f in dataclasses.fields(ResultRow):
        kind = str(f.type)
        values[f.name] = i if "int" in kind else 0.5 if "float" in kind else False if "bool" in kind else f"{f.name}{i}"
    values.update(task="PushT", policy="vita", obs_mode="state", device="cpu", **changes)
    return ResultRow(**values)


def dummy_episode(i: int) -> EpisodeRow:
    return EpisodeRow(row_id=f"row_id{i}", run_id=f"run_id{i}", episode=0, seed=i, success=bool(i % 2), length=10,
                      metric_name="", metric=None)


def write_store(path: str | Path, rows: int) -> Path:
    """A store of ``rows`` whole rows (each with one episode) at ``path``."""
    for i in range(rows):
        append_result(path, dummy_row(i), [dummy_episode(i)])
    return Path(path)


def sweep_status_path(workdir) -> Path:
    """The sweep's status file, ``results/sweeps/sweep-<id>.csv`` (not its ``-leaderboard.csv`` beside it)."""
    (path,) = [p for p in (Path(workdir) / "results" / "sweeps").glob("sweep-*.csv")
               if re.fullmatch(r"sweep-[0-9a-f]+\.csv", p.name)]
    return path
