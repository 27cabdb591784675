"""The command line end to end on tiny budgets, and its error handling."""

import pandas as pd
import pytest
import torch
from helpers.cli import vita_state

from vita_bench.cli import main


def common(store):
    return vita_state(store, 4)


def test_train_eval_leaderboard(workdir, pusht_store_path, capsys):
    assert main(["train", *common(pusht_store_path), "--eval-every", "2", "--eval-episodes", "2", "--envs", "2",
                 "--vectorization", "sync"]) == 0
    run_dirs = list((workdir / "runs" / "PushT").iterdir())
    assert len(run_dirs) == 1 and {"last.pt", "best.pt", "train_log.csv"} <= {p.name for p in run_dirs[0].iterdir()}
    log = pd.read_csv(run_dirs[0] / "train_log.csv")
    assert log["step"].tolist() == [2, 4] and log["eval_success"].notna().all()
    assert log["eval_coverage"].between(0, 1).all()  # PushT's progress metric beside its success

    for _ in range(2):  # the run the flags name, evaluated twice: two rows
        assert main(["eval", *common(pusht_store_path), "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
    out = capsys.readouterr().out
    assert "success" in out and "latency per chunk" in out and "peak inference memory" in out
    results = pd.read_csv(workdir / "results" / "results.csv")
    assert len(results) == 2
    row = results.iloc[0]
    assert row.task == "PushT" and row.policy == "vita" and row.episodes == 2 and row.obs_mode == "state"
    assert 0 <= row.success_ci_low <= row.success_rate <= row.success_ci_high <= 1
    assert row.latency_ms_median > 0 and row.peak_infer_mem_bytes > 0 and row.params_head < row.params_total
    assert row.metric_name == "coverage" and 0 <= row.metric_mean <= 1 and row.device == "cpu"
    assert row.checkpoint_step == row.steps == 4

    assert main(["leaderboard"]) == 0
    board = pd.read_csv(workdir / "results" / "leaderboard.csv")
    assert len(board) == 1 and board.iloc[0].seeds == 1


def test_training_a_complete_run_again_trains_nothing(workdir, pusht_store_path, capsys):
    args = ["train", *common(pusht_store_path), "--eval-every", "0"]
    assert main(args) == 0
    assert "trained 4 steps" in capsys.readouterr().out
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "nothing left to train" in out and "trained 0 steps" in out
    ckpt = torch.load(next((workdir / "runs" / "PushT").iterdir()) / "last.pt", weights_only=True)
    assert ckpt["step"] == 4


@pytest.mark.parametrize(
    "argv, message",
    [
        (["eval", "--policy", "nope", "--task", "PushT"], "unknown policy 'nope'; valid policies: .*vita"),
        (["eval", "--policy", "vita", "--task", "Nope"], "unknown task 'Nope'; valid tasks: .*PushT"),
        (["train", "--policy", "vita", "--task", "PushT", "--set", "nope=1"], "unknown config field 'nope'"),
        (["train", "--policy", "vita", "--task", "PushT", "--set", "latent_dim=big"], "bad value 'big' for latent_dim"),
        (["train", "--policy", "vita", "--task", "PushT", "--set", "latent_dim"], "expected key=value"),
        (["train", "--policy", "vita", "--task", "PushT", "--preset", "huge"], "unknown preset 'huge'.*cpu"),
        (["train", "--policy", "vita", "--task", "PushT", "--device", "tpu"], "unknown device 'tpu'"),
        (["eval", "--policy", "vita", "--task", "PushT", "--checkpoint", "missing.pt"], "missing.pt does not exist"),
        (["train", "--policy", "vita", "--task", "PushT", "--demos-path", "nowhere.zarr"], "nowhere.zarr does not exist"),
    ],
)
def test_bad_input_gives_one_clear_line(workdir, capsys, argv, message):
    import re

    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vita-bench: error:") and re.search(message, err[0])


@pytest.mark.parametrize("argv", [["eval", "--policy", "vita", "--task", "PushT", "--obs", "pixels"],
                                  ["eval", "--policy", "vita", "--task", "PushT", "--episodes", "0"],
                                  ["eval", "--policy", "vita", "--task", "PushT", "--seed", str(2**32)],
                                  ["eval", "--policy", "vita", "--task", "PushT", "--eval-seed", str(2**63)]])
def test_bad_option_values_exit_nonzero(workdir, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error: argument --" in err[0] and "(see `vita-bench eval --help`)" in err[0]


def test_corrupt_checkpoint(workdir, capsys):
    (workdir / "bad.pt").write_bytes(b"not a checkpoint")
    assert main(["eval", "--policy", "vita", "--task", "PushT", "--checkpoint", "bad.pt"]) == 2
    assert "bad.pt is corrupt" in capsys.readouterr().err


def test_corrupt_results_store_is_never_overwritten(workdir, pusht_store_path, capsys):
    assert main(["train", *common(pusht_store_path), "--eval-every", "0"]) == 0
    results = workdir / "results" / "results.csv"
    results.parent.mkdir()
    garbage = b'task,policy\n"unterminated\n\x00\xff'
    results.write_bytes(garbage)
    assert main(["eval", *common(pusht_store_path), "--episodes", "1", "--vectorization", "sync"]) == 2
    assert "results.csv is not a vita-bench results store" in capsys.readouterr().err  # its header is another's
    assert results.read_bytes() == garbage


def test_checkpoint_of_another_policy_or_task_is_refused(workdir, pusht_store_path, capsys):
    assert main(["train", *common(pusht_store_path), "--eval-every", "0"]) == 0
    ckpt = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    assert main(["eval", "--policy", "vita", "--task", "Can", "--checkpoint", str(ckpt)]) == 2
    assert "policy for task 'PushT'; --task Can contradicts it" in capsys.readouterr().err


def test_progress_in_a_log_file_is_one_line_per_update(capsys):
    from vita_bench.progress import progress_bar

    bar = progress_bar(range(3), desc="work", mininterval=0)  # pytest's stderr is not a terminal
    for _ in bar:
        bar.set_postfix(x=1, refresh=False)
    bar.close()
    err = capsys.readouterr().err
    assert "\r" not in err and len(err.splitlines()) >= 3 and all(line.startswith("work") for line in err.splitlines())


def test_devices_auto_and_unavailable():
    from vita_bench.errors import UsageError
    from vita_bench.policies.runner import resolve_device

    assert resolve_device("auto").type in ("cuda", "mps", "cpu")
    if not torch.backends.mps.is_available():
        with pytest.raises(UsageError, match="MPS backend is not available"):
            resolve_device("mps")
    with pytest.raises(UsageError, match="valid devices: auto, cpu, cuda, mps"):
        resolve_device("tpu")


def test_a_reader_that_leaves_early_ends_the_command_quietly():
    """`vita-bench tasks | head -1`: once the reader has closed the pipe, no error line, the SIGPIPE status."""
    import subprocess
    import sys

    command = subprocess.Popen([sys.executable, "-m", "vita_bench", "tasks"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE)
    command.stdout.close()  # the reader leaves before the first line is written
    _, err = command.communicate(timeout=120)
    assert command.returncode == 141 and b"error" not in err, err
