"""The sweep driver: schedules jobs on Ray, retries failures, records every outcome, resumes.

- A job whose run already has a row for the sweep's protocol in the results store is skipped, so
  rerunning an interrupted (or finished) sweep does only what is missing. The check is made when
  the sweep is planned, again when a job starts (on its worker, when it sees the store) and again
  under the store's lock before its row is appended, so two sweeps sharing cells on one store
  never record a cell twice.
- A rerun keeps the status file's record of what ran: a job done earlier stays "done" with its
  attempts, seconds, node and row id; "skipped" is for a job whose row some other command made.
- A job that fails is retried ``retries`` times, then recorded as failed with its error line; the
  sweep goes on.
- The driver writes every job's ``eval_info.json`` beside the results store, then appends its row
  (under the store's lock), and rewrites the sweep's status file (one row per job) atomically after
  each outcome.

Ray runs the jobs: a local instance by default (``ray.init()``, nothing to set up), or a cluster
given by ``address`` or ``RAY_ADDRESS`` (after ``ray start --head`` on one machine and
``ray start --address=HEAD:6379`` on the others). Each job asks for ``cpus_per_job`` CPUs and
``gpus_per_job`` GPUs (fractions share a GPU), and Ray starts as many at once as the resources allow.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from vita_bench.errors import UsageError
from vita_bench.evaluation.eval_info import save_eval_info_text
from vita_bench.fileio import atomic_write
from vita_bench.leaderboard.results import append_rows, check_store, done_keys, row_of
from vita_bench.progress import progress_bar
from vita_bench.sweep.cluster import check_feasible, check_reachable, local_instance_token
from vita_bench.sweep.grid import Job, sweep_id
from vita_bench.sweep.job import PRIVATE_STORE, JobOutcome
from vita_bench.workspace import Workspace

STATUS_COLUMNS = ["job", "task", "policy", "seed", "overrides", "run_id", "protocol_id", "status", "attempts",
                  "seconds", "node", "row_id", "error"]


@dataclass
class SweepOptions:
    """How the sweep runs; nothing here changes a job's result."""

    results: Path
    runs: Path
    data: Path
    cpus_per_job: float = 1.0
    gpus_per_job: float = 0.0
    retries: int = 1
    address: str | None = None
    device: str = "auto"
    progress: bool = True

    def __post_init__(self) -> None:
        if self.cpus_per_job <= 0 or self.gpus_per_job < 0 or self.retries < 0:
            raise UsageError(f"--cpus-per-job must be > 0, --gpus-per-job >= 0 and --retries >= 0; got "
                             f"{self.cpus_per_job}, {self.gpus_per_job} and {self.retries}")
        for name in ("results", "runs", "data"):  # workers start elsewhere: give them absolute paths
            setattr(self, name, Path(getattr(self, name)).resolve())


@dataclass
class SweepReport:
    status: pd.DataFrame
    status_path: Path
    earlier: int = 0
    """Jobs that are "done" from an earlier call of this sweep (not run by this one)."""

    def count(self, status: str) -> int:
        return int((self.status.status == status).sum())

    @property
    def ran(self) -> int:
        """Jobs this call ran to a row."""
        return self.count("done") - self.earlier

    @property
    def had_results(self) -> int:
        """Jobs this call did not run because the store held their row."""
        return self.count("skipped") + self.earlier


def status_path(results: Path, jobs: list[Job]) -> Path:
    return results.parent / "sweeps" / f"sweep-{sweep_id(jobs)}.csv"


def _execution_flags(options: SweepOptions) -> list[str]:
    workers = str(max(1, int(options.cpus_per_job)))
    return ["--data", str(options.data), "--runs", str(options.runs), "--device", options.device, "--quiet",
            "--envs", workers, "--demo-workers", workers]


def _status_row(job: Job, index: int) -> dict:
    return {"job": index, "task": job.run.task, "policy": job.run.policy, "seed": job.run.seed,
            "overrides": " ".join(f"{k}={v}" for k, v in job.overrides.items()), "run_id": job.run.run_id,
            "protocol_id": job.protocol.protocol_id, "status": "pending", "attempts": 0, "seconds": 0.0,
            "node": "", "row_id": "", "error": ""}


def _earlier_status(path: Path) -> dict[tuple[str, str], dict]:
    """The "done" rows of this sweep's status file from an earlier call, by (run_id, protocol_id);
    an unreadable or older-format file counts as none (it is rewritten)."""
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (OSError, ValueError, UnicodeDecodeError, pd.errors.ParserError, pd.errors.EmptyDataError):
        return {}
    if list(frame.columns) != STATUS_COLUMNS:
        return {}
    return {(r["run_id"], r["protocol_id"]): r for r in frame.to_dict("records") if r["status"] == "done"}


def _keep_earlier(row: dict, earlier: dict) -> None:
    """``row`` (a job the store holds) takes the earlier call's record of running it."""
    row.update(status="done", attempts=int(earlier["attempts"] or 0), seconds=float(earlier["seconds"] or 0.0),
               node=earlier["node"], row_id=earlier["row_id"], error="")


def _start_ray(address: str | None, cpus: float, gpus: float = 0.0) -> bool:
    """Connect to (or start) Ray, refusing an address that does not answer and a request no node can
    run (:mod:`vita_bench.sweep.cluster`); True when this call started it (and so shuts it down)."""
    import ray

    if ray.is_initialized():
        check_feasible(cpus, gpus)
        return False
    address = address or os.environ.get("RAY_ADDRESS")
    if address:
        check_reachable(address)
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            with local_instance_token():
                ray.init(num_cpus=max(os.cpu_count() or 1, int(cpus)), include_dashboard=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError, ray.exceptions.AuthenticationError) as exc:
        raise UsageError(f"cannot start or reach Ray{f' at {address}' if address else ''}: "
                         f"{str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from exc
    try:
        check_feasible(cpus, gpus)
    except UsageError:
        ray.shutdown()
        raise
    return True


def run_sweep(jobs: list[Job], options: SweepOptions, say: Callable[[str], None] = print) -> SweepReport:
    """Run every job that has no result yet; see the module docstring."""
    try:
        import ray
    except ModuleNotFoundError:
        raise UsageError('sweeps run on Ray, which is not installed: pip install -e ".[cluster]"') from None
    from vita_bench.sweep.job import ray_job

    check_store(options.results)
    path = status_path(options.results, jobs)
    rows = [_status_row(job, k) for k, job in enumerate(jobs)]
    done = done_keys(options.results) if options.results.exists() else set()
    earlier = _earlier_status(path) if path.exists() else {}
    todo, kept = [], 0
    for job, row in zip(jobs, rows):
        if job.key in done and job.key in earlier:
            _keep_earlier(row, earlier[job.key])
            kept += 1
        elif job.key in done:
            row.update(status="skipped", row_id=row_of(options.results, job.key))
        else:
            todo.append((job, row))

    def write_status() -> None:
        frame = pd.DataFrame(rows, columns=STATUS_COLUMNS)
        atomic_write(path, lambda tmp: frame.to_csv(tmp, index=False))

    say(f"sweep {sweep_id(jobs)}: {len(jobs)} jobs, {len(jobs) - len(todo)} already have results; status in {path}")
    write_status()
    if not todo:
        return SweepReport(pd.DataFrame(rows, columns=STATUS_COLUMNS), path, kept)

    started = _start_ray(options.address, options.cpus_per_job, options.gpus_per_job)
    # max_retries=0: a failed job is retried by the loop below, which records each attempt.
    remote = ray.remote(num_cpus=options.cpus_per_job, num_gpus=options.gpus_per_job, max_retries=0)(ray_job)
    execution = _execution_flags(options)

    def submit(job: Job, row: dict):
        row["attempts"] += 1
        row["status"] = "running"
        directory = Workspace(runs=options.runs).run_directory(job.run)
        directory.mkdir(parents=True, exist_ok=True)
        return remote.remote(list(job.argv), execution, options.cpus_per_job, str(directory / "sweep-job.log"),
                             str(directory / PRIVATE_STORE), str(options.results), job.key)

    def record(job: Job, row: dict, outcome: JobOutcome) -> None:
        """The job's eval_info.json, then its row unless the store got one meanwhile (another sweep)."""
        row_id = outcome.rows[0]["row_id"]
        written = [save_eval_info_text(text, rid, options.results) for rid, text in outcome.eval_infos.items()]
        appended = False
        try:
            appended = append_rows(options.results, outcome.rows, outcome.episodes, unless_recorded=True)
        finally:
            if not appended:  # no row of ours (another sweep's, or a failed append): no eval_info.json either
                for directory in written:
                    shutil.rmtree(directory, ignore_errors=True)
        if appended:
            row.update(status="done", row_id=row_id, error="")
            return
        row.update(status="skipped", row_id=row_of(options.results, job.key), error="")
        say(f"job {row['job']} ({job.label()}): another sweep recorded this run first; its row is kept")

    pending = {submit(job, row): (job, row) for job, row in todo}
    bar = progress_bar(total=len(todo), desc="sweep", unit="job", disable=not options.progress)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            job, row = pending.pop(ready[0])
            try:
                outcome: JobOutcome = ray.get(ready[0])
            except ray.exceptions.RayError as exc:  # the worker died, was killed, or lost its node
                outcome = JobOutcome(-1, 0.0, error=f"{type(exc).__name__}: {str(exc).splitlines()[0]}")
            row.update(seconds=round(row["seconds"] + outcome.seconds, 1), node=outcome.node, error=outcome.error)
            if outcome.recorded_as:  # the store got the row after planning: nothing ran
                row.update(status="skipped", row_id=outcome.recorded_as, error="")
            elif outcome.ok:
                record(job, row, outcome)
            elif row["attempts"] <= options.retries:
                say(f"job {row['job']} ({job.label()}) failed, retrying: {outcome.error}")
                pending[submit(job, row)] = (job, row)
                write_status()
                continue
            else:
                row["status"] = "failed"
                say(f"job {row['job']} ({job.label()}) failed after {row['attempts']} attempts: {outcome.error}")
            write_status()
            bar.update(1)
            bar.set_postfix(done=sum(r["status"] == "done" for r in rows),
                            failed=sum(r["status"] == "failed" for r in rows), running=len(pending), refresh=False)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        for _, row in pending.values():
            row["status"] = "interrupted"
        write_status()
        raise
    finally:
        bar.close()
        if started:
            ray.shutdown()
    return SweepReport(pd.DataFrame(rows, columns=STATUS_COLUMNS), path, kept)


def write_sweep_leaderboard(jobs: list[Job], results: Path, status: Path) -> tuple[pd.DataFrame | None, Path]:
    """The leaderboard of the sweep's configurations under its protocol, beside its status file."""
    from vita_bench.leaderboard.aggregate import compact, leaderboard
    from vita_bench.leaderboard.results import read_results, write_table

    path = status.with_name(status.stem + "-leaderboard.csv")
    if not results.exists():
        return None, path
    frame = read_results(results)
    keys = {job.key for job in jobs}
    mine = frame[[key in keys for key in zip(frame["run_id"], frame["protocol_id"])]]
    if mine.empty:
        return None, path
    table = leaderboard(mine)
    write_table(table, path)
    return compact(table), path
