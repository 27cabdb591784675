"""What a sweep records (the driver with an in-process Ray, tests/helpers/fake_ray.py): every sweep
row gets its eval_info.json, a job's log names its private store in its run directory, a rerun of
a finished sweep keeps the status file's record of what ran, and a cell another sweep recorded
meanwhile is never recorded twice (checked when the job starts, and under the store's lock before
the append)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd
import pytest
from helpers.cli import TINY
from helpers.fake_ray import fake_ray
from helpers.results import dummy_episode, dummy_row, sweep_status_path

from vita_bench.cli import main
from vita_bench.leaderboard.results import append_rows, read_results
from vita_bench.sweep.job import JobOutcome

TINY_SET = [TINY[i + 1] for i, flag in enumerate(TINY) if flag == "--set"]
RECORD = ["status", "attempts", "seconds", "node", "row_id"]


@pytest.fixture
def in_process_ray(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", fake_ray())


def _flags(store) -> list[str]:
    flags = ["sweep", "--tasks", "PushT", "--policies", "vita", "--obs", "state", "--preset", "cpu",
             "--demos-path", str(store), "--steps", "2", "--batch-size", "8", "--episodes", "1", "--quiet",
             "--seeds", "0", "--set-grid", "lr=3e-4"]
    for pair in TINY_SET:
        flags += ["--set", pair]
    return flags


def _status(workdir) -> pd.DataFrame:
    path = sweep_status_path(workdir)
    return pd.read_csv(path, dtype=str, keep_default_na=False)


def test_sweep_rows_reruns_and_overlaps(in_process_ray, workdir, pusht_store_path, capsys, monkeypatch):
    assert main(_flags(pusht_store_path)) == 0
    row_id = read_results("results/results.csv").row_id[0]
    info = json.loads((workdir / "results" / "results_evals" / row_id / "eval_info.json").read_text())
    assert info["row_id"] == row_id and len(info["per_episode"]) == 1  # a sweep row has its eval_info.json
    log = next((workdir / "runs").rglob("sweep-job.log"))
    private = Path(log.read_text().split("--results ")[1].split()[0])
    assert private.is_file() and private.parent.parent == log.parent  # named in the log, kept, in the run
    first = _status(workdir)
    assert first.status.tolist() == ["done"] and first.attempts.tolist() == ["1"] and first.row_id[0] == row_id

    # Rerunning the finished sweep keeps the record of what ran (not "skipped, 0 attempts").
    capsys.readouterr()
    assert main(_flags(pusht_store_path)) == 0
    assert "0 run, 1 skipped (had results)" in capsys.readouterr().out
    assert _status(workdir)[RECORD].values.tolist() == first[RECORD].values.tolist()

    # Another sweep planned before that row existed: its job looks again when it starts, runs nothing.
    monkeypatch.setattr("vita_bench.sweep.driver.done_keys", lambda path: set())
    assert main(_flags(pusht_store_path)) == 0
    assert "0 run, 1 skipped (had results)" in capsys.readouterr().out
    assert len(read_results("results/results.csv")) == 1

    # ... or it started before the row existed and finished after: the driver checks under the lock.
    twin = {**read_results("results/results.csv").astype(str).iloc[0].to_dict(), "row_id": "twin00000000"}

    def finished_twin(*args, **kwargs):
        return JobOutcome(0, 1.0, rows=[twin], eval_infos={"twin00000000": "{}"}, node="elsewhere")

    monkeypatch.setattr("vita_bench.sweep.job.ray_job", finished_twin)
    assert main(_flags(pusht_store_path)) == 0
    assert "another sweep recorded this run first" in capsys.readouterr().out
    assert read_results("results/results.csv").row_id.tolist() == [row_id]
    assert not (workdir / "results" / "results_evals" / "twin00000000").exists()
    assert _status(workdir).status.tolist() == ["skipped"] and _status(workdir).row_id[0] == row_id


def test_an_append_checks_the_key_again_under_the_lock(tmp_path):
    store = tmp_path / "results.csv"
    row = dummy_row(0, run_id="r", protocol_id="p")
    assert append_rows(store, [row.to_dict()], [dummy_episode(0).__dict__], unless_recorded=True)
    before = store.read_bytes()
    twin = dummy_row(1, run_id="r", protocol_id="p")  # the same cell, evaluated by an overlapping sweep
    assert not append_rows(store, [twin.to_dict()], [dummy_episode(1).__dict__], unless_recorded=True)
    assert store.read_bytes() == before
