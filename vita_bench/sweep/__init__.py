"""Sweeps over tasks x policies x seeds x config values on Ray: see :mod:`vita_bench.sweep.driver`."""

from vita_bench.sweep.driver import SweepOptions, SweepReport, run_sweep
from vita_bench.sweep.grid import Job, SweepSpec, expand, load_sweep_file, parse_grid, parse_seeds

__all__ = ["Job", "SweepOptions", "SweepReport", "SweepSpec", "expand", "load_sweep_file", "parse_grid",
           "parse_seeds", "run_sweep"]
