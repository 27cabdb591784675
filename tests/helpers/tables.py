"""Inputs of the table and figure commands: a results store of filler rows, a run directory with a
training log."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from vita_bench.leaderboard.results import append_result
from vita_bench.leaderboard.schema import ResultRow
from vita_bench.training.log import TrainLog


def results_store(path: Path, n: int = 3) -> Path:
    """A results store of ``n`` rows of filler values (the leaderboard aggregates them)."""
    for i in range(n):
        values = {}
        for f in dataclasses.fields(ResultRow):
            kind = str(f.type)
            values[f.name] = i if "int" in kind else 0.5 if "float" in kind else False if "bool" in kind else f"{f.name}{i}"
        append_result(path, ResultRow(**values))
    return path


def run_with_log(directory: Path, losses: list[float]) -> Path:
    """A run directory whose ``train_log.csv`` logs ``losses`` (what ``plot curves`` reads)."""
    log = TrainLog(directory / "train_log.csv", 0)
    for step, loss in enumerate(losses, start=1):
        log.write(10 * step, loss, 1e-4, 5.0, None, {"fm": loss / 2}, None, (30.0 * step, 45.0 * step))
    log.close()
    return directory
