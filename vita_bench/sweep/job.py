"""One sweep job on a worker: ``vita-bench eval`` for one run identity, in its own process.

The job runs the ordinary pipeline in a fresh interpreter (as diffusion_policy's Ray launcher runs
each job as a subprocess): a crash, a CUDA context or a leaked thread pool dies with the job, and
the rendering rules hold as for any command (``MUJOCO_GL`` set before MuJoCo is imported, workers
started by forkserver/spawn). The job writes its results row to a private store,
``<run directory>/.sweep-job/results.csv`` (emptied when an attempt starts, kept after it, so the
job's log names files that exist and a killed sweep leaves nothing in ``/tmp``), and returns the
CSV rows and the evaluation's ``eval_info.json`` as text; the driver is the one writer of the
sweep's results store, so workers on other machines need no shared results file.

A job first looks in the sweep's results store (when its worker can see it): a row of its run
and protocol recorded since the sweep was planned (another sweep sharing the cell) ends the job
at once, as skipped.
"""

from __future__ import annotations

import csv
import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from vita_bench.errors import UsageError
from vita_bench.evaluation.eval_info import evals_root
from vita_bench.leaderboard.results import episodes_path, row_of

PRIVATE_STORE = ".sweep-job"
"""The job's private results directory inside its run directory (a dot name: not one of the run's files)."""


@dataclass
class JobOutcome:
    returncode: int
    seconds: float
    rows: list[dict[str, str]] = field(default_factory=list)
    episodes: list[dict[str, str]] = field(default_factory=list)
    error: str = ""
    """The command's one error line (its last line on stderr) when it failed."""
    node: str = ""
    eval_infos: dict[str, str] = field(default_factory=dict)
    """Row id -> the text of that evaluation's ``eval_info.json``."""
    recorded_as: str = ""
    """The row id the results store already held for the job's run and protocol (the job did not run)."""

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and len(self.rows) == 1


def job_environment(cpus: float, gpu_ids: list) -> dict[str, str]:
    """The job's environment: headless rendering, threads = the CPUs it was given, its GPU for EGL."""
    env = dict(os.environ)
    env.setdefault("MUJOCO_GL", "egl")
    threads = str(max(1, int(cpus)))
    env["OMP_NUM_THREADS"] = threads  # torch's default oversubscribes a machine shared by several jobs
    env["MKL_NUM_THREADS"] = threads
    if gpu_ids:
        # Ray sets CUDA_VISIBLE_DEVICES to the job's GPU; EGL counts devices on its own, by the same
        # physical index.
        env["MUJOCO_EGL_DEVICE_ID"] = str(gpu_ids[0])
    return env


def _die_with_parent() -> None:
    """Linux: the job's process gets SIGTERM when the Ray worker running it dies (a cancelled sweep)."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except OSError:
        pass


def _read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def recorded_row(store: str | None, key: tuple[str, str] | None) -> str:
    """The row id ``store`` holds for ``key`` (run_id, protocol_id), or ``""``; a store this worker
    cannot see or read is left to the driver, which checks again before it appends."""
    if not store or key is None or not Path(store).is_file():
        return ""
    try:
        return row_of(store, key)
    except (UsageError, OSError):
        return ""


def _eval_infos(results: Path, rows: list[dict[str, str]]) -> dict[str, str]:
    infos = {}
    for row in rows:
        info = evals_root(results) / row["row_id"] / "eval_info.json"
        if info.is_file():
            infos[row["row_id"]] = info.read_text()
    return infos


def run_job(argv: list[str], execution: list[str], cpus: float, gpu_ids: list, log: str | None,
            private: str | Path, store: str | None = None, key: tuple[str, str] | None = None) -> JobOutcome:
    """Run ``vita-bench eval ARGV EXECUTION`` to completion into the private results directory
    ``private`` (emptied first); its output goes to ``log`` (appended). Unless ``store`` (the sweep's
    results) already holds a row for ``key``: then nothing runs (module docstring)."""
    t0 = time.perf_counter()
    existing = recorded_row(store, key)
    if existing:
        return JobOutcome(0, time.perf_counter() - t0, node=os.uname().nodename, recorded_as=existing)
    private = Path(private)
    shutil.rmtree(private, ignore_errors=True)  # an earlier attempt's rows are not this attempt's
    private.mkdir(parents=True)
    results = private / "results.csv"
    command = [sys.executable, "-m", "vita_bench", "eval", *argv, *execution, "--results", str(results)]
    stderr_path = private / "stderr.txt"
    out = open(log, "a") if log else subprocess.DEVNULL
    try:
        if log:
            out.write(f"$ {' '.join(command)}\n")
            out.flush()
        with stderr_path.open("w") as err:
            returncode = subprocess.run(command, stdout=out, stderr=err, env=job_environment(cpus, gpu_ids),
                                        preexec_fn=_die_with_parent if sys.platform == "linux" else None).returncode
    finally:
        if log:
            out.close()
    stderr = stderr_path.read_text(errors="replace")
    if log:
        with open(log, "a") as f:
            f.write(stderr)
    lines = [line for line in stderr.splitlines() if line.strip()]
    error = "" if returncode == 0 else (lines[-1] if lines else f"exit status {returncode}")
    rows = _read_rows(results)
    return JobOutcome(returncode, time.perf_counter() - t0, rows, _read_rows(episodes_path(results)),
                      error, os.uname().nodename, _eval_infos(results, rows))


def ray_job(argv: list[str], execution: list[str], cpus: float, log: str | None, private: str,
            store: str | None = None, key: tuple[str, str] | None = None) -> JobOutcome:
    """:func:`run_job` as a Ray task runs it, with the GPUs Ray gave the task."""
    import ray

    return run_job(argv, execution, cpus, ray.get_gpu_ids(), log, private, store, key)
