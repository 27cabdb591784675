"""Nothing left behind: a `demos --workers 2` killed with SIGKILL takes its pool workers, the
forkserver and the resource tracker with it (bounded waits); a sweep job's private results store
lives in its run directory (never in /tmp), so its log names files that exist, and each attempt
starts it empty."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from helpers.processes import kill_all, session_members, wait_until

from vita_bench.sweep.job import PRIVATE_STORE, run_job

ROOT = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
            "MUJOCO_GL": "egl", "OMP_NUM_THREADS": "1"}


def test_killed_demos_leave_no_workers_forkserver_or_tracker(tmp_path):
    command = [sys.executable, "-m", "vita_bench", "demos", "--task", "PushT", "--episodes", "2000", "--no-images",
               "--workers", "2", "--out", str(tmp_path / "demos.zarr"), "--quiet"]
    parent = subprocess.Popen(command, env=_env(), start_new_session=True, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        # the parent, the resource tracker, the forkserver and two workers forked from it
        started = wait_until(lambda: len(session_members(parent.pid)) >= 5, timeout=240)
        assert started, session_members(parent.pid)
        parent.send_signal(signal.SIGKILL)
        parent.wait(30)
        gone = wait_until(lambda: not session_members(parent.pid), timeout=240)
        assert gone, session_members(parent.pid)
    finally:
        parent.kill()
        kill_all(session_members(parent.pid))


def test_a_sweep_job_keeps_its_private_store_in_its_run_directory(tmp_path):
    run_dir = tmp_path / "runs" / "PushT" / "some-run"
    private = run_dir / PRIVATE_STORE
    log = run_dir / "sweep-job.log"
    run_dir.mkdir(parents=True)
    private.mkdir()
    (private / "results.csv").write_text("a stale attempt's rows\n")
    before = {p.name for p in Path(os.environ.get("TMPDIR", "/tmp")).glob("vita-bench-job-*")}
    # a bad flag: the eval fails at once (before torch is imported), which is all this test needs
    outcome = run_job(["--episodes", "0"], ["--quiet"], 1, [], str(log), private)
    assert not outcome.ok and "--episodes" in outcome.error
    assert not (private / "results.csv").exists() and (private / "stderr.txt").exists()  # emptied, then used
    assert f"--results {private / 'results.csv'}" in log.read_text()  # the log names the job's own store
    assert {p.name for p in Path(os.environ.get("TMPDIR", "/tmp")).glob("vita-bench-job-*")} == before


def test_a_job_whose_row_was_recorded_meanwhile_does_not_run(tmp_path):
    from helpers.results import dummy_row

    from vita_bench.leaderboard.results import append_result

    store = tmp_path / "results.csv"
    append_result(store, dummy_row(0, run_id="r1", protocol_id="p1", row_id="abc"))
    private = tmp_path / "run" / PRIVATE_STORE
    outcome = run_job(["--policy", "nope"], [], 1, [], None, private, str(store), ("r1", "p1"))
    assert outcome.recorded_as == "abc" and not outcome.rows and not private.exists()  # nothing ran
