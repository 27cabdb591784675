"""Where a command's files live: demo stores, run directories and the results store.

The command line resolves one :class:`Workspace` from its flags (``--data``, ``--runs``,
``--run-dir``, ``--results``) and hands it down; :meth:`Workspace.run_directory` is the one place
that says which directory holds a run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

DEFAULT_DATA = "data"
DEFAULT_RUNS = "runs"
DEFAULT_RESULTS = "results/results.csv"


class NamedRun(Protocol):
    """What names a run directory (a :class:`~vita_bench.runspec.RunSpec`)."""

    task: str

    @property
    def name(self) -> str: ...


@dataclass(frozen=True)
class Workspace:
    data: Path = Path(DEFAULT_DATA)
    """Root of the scripted demo stores (``<data>/<task>/demos-....zarr``)."""
    runs: Path = Path(DEFAULT_RUNS)
    """Root of the run directories (``<runs>/<task>/<run name>``)."""
    results: Path = Path(DEFAULT_RESULTS)
    """The results store rows are appended to."""
    run_dir: Path | None = None
    """One run's directory given explicitly (``--run-dir``); ``None``: named under ``runs``."""

    def __post_init__(self):
        for name in ("data", "runs", "results"):
            object.__setattr__(self, name, Path(getattr(self, name)))
        if self.run_dir is not None:
            object.__setattr__(self, "run_dir", Path(self.run_dir))

    def run_directory(self, spec: NamedRun) -> Path:
        """The directory of the run ``spec``: the explicit one if given, else ``runs/<task>/<run name>``."""
        return self.run_dir if self.run_dir is not None else self.runs / spec.task / spec.name
