"""Faults a user (or a careless script) causes: nothing lost, one line, a non-zero exit.

One test (or a few) per item of the reliability contract in the "Guarantees" of docs/guarantees.md. The
environment, episode-store, file-writing and registry faults have their own modules:
tests/envs/test_env_input_checks.py, tests/test_store_validation.py, tests/test_fileio.py and
tests/test_registry.py.
"""

from __future__ import annotations

import dataclasses
import errno
import multiprocessing
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest
import torch
from helpers.cli import TINY, one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.leaderboard.results import append_result, episodes_path
from vita_bench.leaderboard.schema import RESULT_COLUMNS, ResultRow

QUICK_EVAL = ["--episodes", "1", "--envs", "1", "--vectorization", "sync"]


def dummy_row(i: int) -> ResultRow:
    values = {}
    for f in dataclasses.fields(ResultRow):
        kind = str(f.type)
        values[f.name] = i if "int" in kind else 0.5 if "float" in kind else False if "bool" in kind else f"{f.name}{i}"
    return ResultRow(**values)


def _append_rows(path: str, start: int, count: int) -> None:
    for i in range(start, start + count):
        append_result(path, dummy_row(i))


# 1 -------------------------------------------------------------------------------------------
def test_concurrent_appends_keep_every_row(tmp_path):
    path = str(tmp_path / "results.csv")
    context = multiprocessing.get_context("fork")  # the children only write CSV files, they never render
    workers = [context.Process(target=_append_rows, args=(path, 10 * k, 10)) for k in range(6)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
    assert [w.exitcode for w in workers] == [0] * 6
    frame = pd.read_csv(path)
    assert sorted(frame.seed) == list(range(60)) and list(frame.columns) == RESULT_COLUMNS


# 2 -------------------------------------------------------------------------------------------
KILLED_SAVE = textwrap.dedent("""
    import os, signal, sys
    from vita_bench.training import checkpoint
    from vita_bench.cli import main

    def dying_save(self, path):  # killed while the checkpoint's temporary file is half written
        def write(tmp):
            tmp.write_bytes(b"half a checkpoint")
            os.kill(os.getpid(), signal.SIGKILL)
        checkpoint.atomic_write(path, write)

    checkpoint.Checkpoint.save = dying_save
    sys.exit(main(sys.argv[1:]))
""")


def test_killed_save_leaves_no_temp_and_no_repeated_log_rows(workdir, pusht_store_path, capsys):
    args = ["train", *vita_state(pusht_store_path, 4, "--eval-every", "0")]
    proc = subprocess.run([sys.executable, "-c", KILLED_SAVE, *args], cwd=workdir, capture_output=True, timeout=300)
    assert proc.returncode == -9
    run_dir = next((workdir / "runs" / "PushT").iterdir())
    assert [p.name for p in run_dir.glob(".last.pt.*.tmp")] and not (run_dir / "last.pt").exists()
    assert pd.read_csv(run_dir / "train_log.csv").step.tolist() == [4]  # the killed run's row

    capsys.readouterr()
    assert main(args) == 0 and "trained 4 steps" in capsys.readouterr().out  # the rerun, in this process
    assert not list(run_dir.glob(".last.pt.*.tmp"))
    assert pd.read_csv(run_dir / "train_log.csv").step.tolist() == [4]


def test_resume_reports_the_steps_this_call_trained(workdir, pusht_store_path, capsys, monkeypatch):
    from vita_bench.training import trainer

    monkeypatch.setattr(trainer.TrainOptions, "__init__", _checkpoint_every_2(trainer.TrainOptions.__init__))
    save = trainer.Checkpoint.save

    def stop_after_step_2(self, path):
        save(self, path)
        if self.step == 2:
            raise KeyboardInterrupt

    monkeypatch.setattr(trainer.Checkpoint, "save", stop_after_step_2)
    args = ["train", *vita_state(pusht_store_path, 4, "--eval-every", "0")]
    assert main(args) == 130
    monkeypatch.setattr(trainer.Checkpoint, "save", save)
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "resuming" in out and "from step 2 of 4" in out and "trained 2 steps" in out


def _checkpoint_every_2(init):
    def patched(self, *args, **kwargs):
        init(self, *args, **{**kwargs, "checkpoint_every": 2, "log_every": 1})

    return patched


def test_a_run_being_trained_elsewhere_is_refused(workdir, pusht_store_path, capsys):
    from vita_bench.fileio import locked

    args = ["train", *vita_state(pusht_store_path, 4, "--eval-every", "0", "--run-dir", "busy")]
    with locked(workdir / "busy" / "last.pt"):  # as another training process holds it
        assert main(args) == 2
    assert "busy/last.pt is in use by another vita-bench process" in one_error_line(capsys)
    assert main(args) == 0


# 3 -------------------------------------------------------------------------------------------
def results_dir_read_only(monkeypatch) -> None:
    """Temporary files (every atomic write's first step) cannot be made in a directory named results."""
    import tempfile

    real = tempfile.mkstemp

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).name == "results":
            raise PermissionError(errno.EACCES, "Permission denied", str(dir))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr("vita_bench.fileio.tempfile.mkstemp", read_only)


def test_unwritable_results_are_refused_before_any_work(workdir, pusht_store_path, capsys, monkeypatch):
    results_dir_read_only(monkeypatch)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 2
    assert "results is not writable" in one_error_line(capsys)
    assert not (workdir / "runs").exists()  # nothing was trained


def test_a_read_only_results_store_can_still_be_read(workdir, pusht_store_path, monkeypatch):
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0
    results_dir_read_only(monkeypatch)
    assert main(["leaderboard", "--out", str(workdir / "board.csv")]) == 0


def test_full_disk_during_append_keeps_the_store(workdir, pusht_store_path, capsys, monkeypatch):
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0
    results = workdir / "results" / "results.csv"
    before = results.read_bytes()

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("vita_bench.fileio.os.replace", full)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 2
    assert "No space left on device" in one_error_line(capsys)
    assert results.read_bytes() == before and not list(results.parent.glob(".*.tmp"))


def test_full_disk_while_saving_a_checkpoint_is_one_line(workdir, pusht_store_path, capsys, monkeypatch):
    def unexpected_pos(*args, **kwargs):
        raise RuntimeError("[enforce fail at inline_container.cc:664] . unexpected pos 1088 vs 1024")

    monkeypatch.setattr("vita_bench.training.checkpoint.torch.save", unexpected_pos)
    assert main(["train", *vita_state(pusht_store_path, 4, "--eval-every", "0")]) == 2
    line = one_error_line(capsys)
    assert "cannot write" in line and "last.pt" in line and "is the disk full?" in line
    assert not list((workdir / "runs").rglob("*.tmp"))


# 4 -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("content", [b"just one line of text\n", b'{"task": "PushT"}\n',
                                     b"task,policy,success_rate\nPushT,vita,1\n"])
def test_a_file_that_is_not_a_results_store_is_refused_untouched(workdir, pusht_store_path, capsys, content):
    results = workdir / "other.csv"
    results.write_bytes(content)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL, "--results", str(results)]) == 2
    assert "is not a vita-bench results store" in one_error_line(capsys)
    assert main(["leaderboard", "--results", str(results)]) == 2
    assert "is not a vita-bench results store" in one_error_line(capsys)
    assert results.read_bytes() == content and not (workdir / "runs").exists()


def test_results_naming_a_directory(workdir, pusht_store_path, capsys):
    (workdir / "adir").mkdir()
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL, "--results", "adir"]) == 2
    assert "is a directory" in one_error_line(capsys)
    assert main(["leaderboard", "--results", "adir"]) == 2
    assert "is a directory" in one_error_line(capsys)


# 6 -------------------------------------------------------------------------------------------
def test_run_dir_of_another_task_is_refused(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 4, "--eval-every", "0", "--run-dir", "shared")]) == 0
    assert main(["train", "--policy", "vita", "--task", "CloseBox", "--obs", "state", *TINY, "--demo-episodes", "1",
                 "--run-dir", "shared", "--demo-workers", "1"]) == 2
    assert "belongs to another run" in one_error_line(capsys)


def test_demo_store_of_another_task_is_refused_without_a_stub(workdir, pusht_store_path, capsys):
    assert main(["train", "--policy", "vita", "--task", "Can", "--obs", "state", "--demos-path",
                 str(pusht_store_path), *TINY, "--steps", "4"]) == 2
    assert "task Can needs action dim 7" in one_error_line(capsys)
    assert not (workdir / "runs").exists()


# 8 -------------------------------------------------------------------------------------------
def test_plugin_raising_while_measured_is_a_plugin_error(workdir, pusht_store_path, capsys, monkeypatch):
    from vita_bench.policies import noise
    from vita_bench.policies.vita.modeling import VITAPolicy

    real = VITAPolicy.predict_from_features

    def fails_outside_rollouts(self, features):
        if noise.row_generators(len(features)) is None:
            raise RuntimeError("only works in rollouts")
        return real(self, features)

    monkeypatch.setattr(VITAPolicy, "predict_from_features", fails_outside_rollouts)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 3
    line = one_error_line(capsys)
    assert "plugin error" in line and "raised while its latency and memory were measured" in line
    assert not (workdir / "results" / "results.csv").exists()


# 9 -------------------------------------------------------------------------------------------
def test_data_naming_a_file(workdir, capsys):
    (workdir / "afile").write_text("x")
    assert main(["train", "--policy", "vita", "--task", "PushT", "--obs", "state", *TINY, "--steps", "4", "--data", "afile",
                 "--demo-episodes", "1"]) == 2
    assert "afile" in one_error_line(capsys)


def test_directory_as_checkpoint(workdir, capsys):
    (workdir / "ckdir").mkdir()
    assert main(["eval", "--checkpoint", "ckdir"]) == 2
    assert "is a directory; give a .pt file" in one_error_line(capsys)


def test_edited_checkpoint_internals(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 4, "--eval-every", "0")]) == 0
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    payload = torch.load(last, weights_only=True)
    edits = {
        "stats.pt": {**payload, "stats": {"action": {}}},
        "model.pt": {**payload, "model": {"nope": torch.zeros(1)}, "ema": None},
        "run.pt": {**payload, "run": {"task": "PushT"}},
        "config.pt": {**payload, "config": {**payload["config"], "invented": 1}},
        "noconfig.pt": {k: v for k, v in payload.items() if k != "config"},
    }
    for name, edited in edits.items():
        torch.save(edited, workdir / name)
        assert main(["eval", "--checkpoint", name, *QUICK_EVAL]) == 2, name
        assert f"checkpoint {name}" in one_error_line(capsys), name


# 10 ------------------------------------------------------------------------------------------
def test_files_respect_the_umask_and_keep_their_mode(workdir, pusht_store_path):
    old = os.umask(0o002)
    try:
        assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0
    finally:
        os.umask(old)
    results = workdir / "results" / "results.csv"
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    for path in (results, episodes_path(results), last):
        assert stat.S_IMODE(path.stat().st_mode) == 0o664, path
    os.chmod(results, 0o640)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0
    assert stat.S_IMODE(results.stat().st_mode) == 0o640 and len(pd.read_csv(results)) == 2
