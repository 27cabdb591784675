"""What a training run writes besides checkpoints: ``train_log.csv``, ``config.json``, TensorBoard events.

``train_log.csv`` has the columns ``step, loss, lr, steps_per_s, eval_success, world_size`` (the
processes that trained the row's steps; the loss is the mean over all of them), ``train_wall_s`` and
``train_cpu_s`` (the run's training time up to the row, wall clock and this process's CPU time, over
every session of a resumed run and without the periodic evaluations: the cost of reaching the row), one
``loss_<term>`` column per named loss term of the policy (each the mean over the logging window,
as ``loss`` is) and, with periodic evaluations, one ``eval_<metric>`` column per progress metric
of the task (the mean over the episodes of each episode's maximum: ``eval_stage``,
``eval_coverage``). A column that first appears in a later row widens the file (rewritten
atomically). A resumed run first cuts the rows past its checkpoint.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from vita_bench.errors import UsageError
from vita_bench.fileio import atomic_write
from vita_bench.provenance import git_commit, package_versions
from vita_bench.runspec import RunSpec

CLOCK_COLUMNS = ("train_wall_s", "train_cpu_s")
BASE_COLUMNS = ["step", "loss", "lr", "steps_per_s", "eval_success", "world_size", *CLOCK_COLUMNS]
TERM_PREFIX = "loss_"
EVAL_PREFIX = "eval_"
LOG_KINDS = ("csv", "tensorboard")


def _unreadable(path: Path, exc: Exception) -> UsageError:
    return UsageError(f"{path} is not a readable train_log.csv ({type(exc).__name__}: {str(exc).splitlines()[0][:120]}); "
                      "move it aside to train the run afresh from its checkpoint's step")


def _read(path: Path) -> tuple[list[str] | None, list[dict[str, str]]]:
    if not path.exists() or path.stat().st_size == 0:
        return None, []
    try:
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            return list(reader.fieldnames or []), list(reader)
    except (UnicodeDecodeError, csv.Error) as exc:  # bytes another program wrote, or a cut file
        raise _unreadable(path, exc) from None


def read_log_frame(path: str | Path):
    """``train_log.csv`` as a pandas DataFrame (for figures), or one UsageError when it is not text CSV."""
    import pandas as pd

    path = Path(path)
    try:
        return pd.read_csv(path, encoding="utf-8")
    except (UnicodeDecodeError, ValueError, pd.errors.ParserError) as exc:  # EmptyDataError is a ValueError
        raise _unreadable(path, exc) from None


def _rewrite(path: Path, columns: list[str], rows: list[dict[str, str]]) -> None:
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, columns, restval="", extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)

    atomic_write(path, write)


class TrainLog:
    """The run's ``train_log.csv`` (and, with ``tensorboard_dir``, TensorBoard scalars), from ``start``."""

    def __init__(self, path: str | Path, start: int, tensorboard_dir: str | Path | None = None, world_size: int = 1):
        self.path = Path(path)
        self.world_size = world_size
        columns, rows = _read(self.path)
        kept = [r for r in rows if (r.get("step") or "").isdigit() and int(r["step"]) <= start]
        if columns is not None and len(kept) < len(rows):  # a killed run's rows past its checkpoint are redone
            _rewrite(self.path, columns, kept)
        self.columns = columns
        self.clock_offset = _clock_at(kept[-1]) if kept else (0.0, 0.0)
        """(wall, CPU) training seconds the run had spent before ``start`` (0 for a new run)."""
        self._file = None
        self._tensorboard = None
        if tensorboard_dir is not None:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError as exc:
                raise UsageError("--log tensorboard needs the tensorboard package (pip install tensorboard)") from exc
            self._tensorboard = SummaryWriter(str(tensorboard_dir), purge_step=start + 1 if start else None)

    def write(self, step: int, loss: float, lr: float, steps_per_s: float, eval_success: float | None,
              terms: dict[str, float], eval_metrics: dict[str, float] | None = None,
              clock: tuple[float, float] | None = None) -> None:
        """One row; ``clock`` is the run's (wall, CPU) training seconds so far (see the module docstring)."""
        eval_metrics = eval_metrics or {}
        row = {"step": str(step), "loss": f"{loss:.6f}", "lr": f"{lr:.3e}", "steps_per_s": f"{steps_per_s:.2f}",
               "eval_success": "" if eval_success is None else f"{eval_success:.4f}",
               "world_size": str(self.world_size),
               **dict(zip(CLOCK_COLUMNS, ("", "") if clock is None else (f"{v:.2f}" for v in clock))),
               **{TERM_PREFIX + k: f"{v:.6g}" for k, v in terms.items()},
               **{EVAL_PREFIX + k: f"{v:.4f}" for k, v in eval_metrics.items()}}
        if self.columns is None or not set(row) <= set(self.columns):
            self._widen([*(self.columns or BASE_COLUMNS), *(k for k in row if k not in (self.columns or BASE_COLUMNS))])
        if self._file is None:
            self._file = self.path.open("a", newline="")
        csv.DictWriter(self._file, self.columns, restval="").writerow(row)
        self._file.flush()
        if self._tensorboard is not None:
            self._tensorboard.add_scalar("loss", loss, step)
            self._tensorboard.add_scalar("lr", lr, step)
            for k, v in terms.items():
                self._tensorboard.add_scalar(f"loss/{k}", v, step)
            if eval_success is not None:
                self._tensorboard.add_scalar("eval/success", eval_success, step)
            for k, v in eval_metrics.items():
                self._tensorboard.add_scalar(f"eval/{k}", v, step)
            self._tensorboard.flush()

    def _widen(self, columns: list[str]) -> None:
        self._close_csv()
        _rewrite(self.path, columns, _read(self.path)[1])
        self.columns = columns

    def _close_csv(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def close(self) -> None:
        self._close_csv()
        if self._tensorboard is not None:
            self._tensorboard.close()
            self._tensorboard = None


def _clock_at(row: dict[str, str]) -> tuple[float, float]:
    """A row's (wall, CPU) training seconds; 0 where a log of an older vita-bench has none."""
    values = []
    for column in CLOCK_COLUMNS:
        try:
            values.append(float(row.get(column) or 0.0))
        except ValueError:
            values.append(0.0)
    return values[0], values[1]


def write_config(run_dir: str | Path, spec: RunSpec, config: dict[str, Any], options: dict[str, Any],
                 demo_fingerprint: str, world_size: int = 1) -> Path:
    """``run_dir/config.json``: the run identity, resolved policy config, training options, demo set,
    the processes training it, package versions and git commit, written atomically."""
    document = {
        "run_id": spec.run_id,
        "name": spec.name,
        "run": spec.to_dict(),
        "config": config,
        "train_options": options,
        "demo_fingerprint": demo_fingerprint,
        "world_size": world_size,
        "versions": package_versions(),
        "git": git_commit(),
    }
    path = Path(run_dir) / "config.json"
    return atomic_write(path, lambda tmp: tmp.write_text(json.dumps(document, indent=2, default=str) + "\n"))
