"""Run directories: a directory that is not a run (the user's own config.json or log, or any other
files) is refused before any work and left byte for byte; a real run directory still trains, resumes
and says it is complete (without first announcing training); a non-UTF-8 train_log.csv is one line,
for resume and for ``plot curves``."""

from __future__ import annotations

import json

import pytest
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.training.rundir import check_run_directory


def _train(store, run_dir, steps: int = 2) -> list[str]:
    return ["train", *vita_state(store, steps), "--eval-every", "0", "--run-dir", str(run_dir)]


def _snapshot(directory) -> dict:
    return {p.name: p.read_bytes() for p in directory.iterdir()}


def test_a_directory_of_the_users_own_files_is_refused_untouched(workdir, pusht_store_path, capsys):
    mine = workdir / "mine"
    mine.mkdir()
    (mine / "config.json").write_text(json.dumps({"mine": True}))
    (mine / "train_log.csv").write_text("step,my_data\n1,precious\n")
    before = _snapshot(mine)
    assert main(_train(pusht_store_path, mine)) == 2
    assert "not a vita-bench run directory" in one_error_line(capsys)
    assert _snapshot(mine) == before

    (mine / "config.json").unlink()  # a log without a run's config.json is foreign too
    assert main(_train(pusht_store_path, mine)) == 2
    assert "it holds train_log.csv" in one_error_line(capsys)
    assert (mine / "train_log.csv").read_text() == "step,my_data\n1,precious\n"


def test_any_non_empty_foreign_directory_is_refused(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(UsageError, match="not empty \\(it holds notes.txt\\)"):
        check_run_directory(tmp_path)
    (tmp_path / "notes.txt").unlink()
    (tmp_path / ".last.pt.lock").write_text("")  # this tool's lock and temporary files are no one's data
    (tmp_path / "sweep-job.log").write_text("a sweep job's log, written before its training starts")
    assert check_run_directory(tmp_path) == tmp_path
    assert check_run_directory(tmp_path / "new") == tmp_path / "new"
    (tmp_path / "config.json").write_text("\xff not json")
    with pytest.raises(UsageError, match="config.json names no run"):
        check_run_directory(tmp_path)


def test_a_real_run_directory_resumes_and_completes_quietly(workdir, pusht_store_path, capsys):
    run_dir = workdir / "run"
    assert main(_train(pusht_store_path, run_dir)) == 0
    assert "trained 2 steps" in capsys.readouterr().out
    (run_dir / "last.pt").rename(run_dir / "kept.pt")  # as if killed before the first checkpoint:
    assert main(_train(pusht_store_path, run_dir)) == 0  # config.json names the run, so it trains again
    assert "trained 2 steps" in capsys.readouterr().out
    (run_dir / "kept.pt").unlink()
    assert main(_train(pusht_store_path, run_dir)) == 0
    out = capsys.readouterr().out
    assert "nothing left to train" in out and "training vita" not in out


def test_a_non_utf8_train_log_is_one_line_for_resume_and_plot(workdir, pusht_store_path, capsys):
    run_dir = workdir / "run"
    assert main(_train(pusht_store_path, run_dir)) == 0
    (run_dir / "train_log.csv").write_bytes(b"step,loss\n\xff\xfe\x00garbage\n")
    assert main(["plot", "curves", str(run_dir), "--out", str(workdir / "plots")]) == 2
    assert "is not a readable train_log.csv" in one_error_line(capsys)
    (run_dir / "last.pt").unlink()
    capsys.readouterr()
    assert main(_train(pusht_store_path, run_dir, 4)) == 2  # a resume reads the log to cut it
    assert "is not a readable train_log.csv" in one_error_line(capsys)
