"""The command line end to end on tiny budgets, and its error handling."""

import pandas as pd
import pytest
import torch

from vita_bench.cli import main

TINY = ["--preset", "cpu", "--set", "latent_dim=32", "--set", "flow_layers=1", "--set", "decoder_blocks=1",
        "--set", "state_hidden_dim=32", "--steps", "4", "--batch-size", "8", "--quiet"]


@pytest.fixture
def workdir(tmp_path, monkeypatch, pusht_store_path):
    monkeypatch.chdir(tmp_path)
    return tmp_path


def common(store):
    return ["--policy", "vita", "--task", "PushT", "--obs", "state", "--demos-path", str(store)] + TINY


def test_train_eval_leaderboard(workdir, pusht_store_path, capsys):
    assert main(["train", *common(pusht_store_path), "--eval-every", "2", "--eval-episodes", "2", "--envs", "2",
                 "--vectorization", "sync"]) == 0
    run_dirs = list((workdir / "runs" / "PushT").iterdir())
    assert len(run_dirs) == 1 and {"last.pt", "best.pt", "train_log.csv"} <= {p.name for p in run_dirs[0].iterdir()}
    log = pd.read_csv(run_dirs[0] / "train_log.csv")
    assert log["step"].tolist() == [2, 4] and log["eval_success"].notna().all()

    for _ in range(2):  # finds the newest checkpoint; two rows for the same seed
        assert main(["eval", *common(pusht_store_path), "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
    out = capsys.readouterr().out
    assert "success" in out and "latency per chunk" in out and "peak inference memory" in out
    results = pd.read_csv(workdir / "results" / "results.csv")
    assert len(results) == 2
    row = results.iloc[0]
    assert row.task == "PushT" and row.policy == "vita" and row.episodes == 2 and row.obs_mode == "state"
    assert 0 <= row.success_ci_low <= row.success_rate <= row.success_ci_high <= 1
    assert row.latency_ms_median > 0 and row.peak_infer_mem_bytes > 0 and row.params_head < row.params_total
    assert 0 <= row.mean_coverage <= 1 and row.device == "cpu" and row.train_steps == 4

    assert main(["leaderboard"]) == 0
    board = pd.read_csv(workdir / "results" / "leaderboard.csv")
    assert len(board) == 1 and board.iloc[0].seeds == 1


def test_train_resumes_from_last_checkpoint(workdir, pusht_store_path, capsys):
    args = ["train", *common(pusht_store_path), "--eval-every", "0"]
    assert main(args) == 0
    more = [a if a != "4" else "6" for a in args]
    assert main(more) == 0
    assert "resuming" in capsys.readouterr().out
    ckpt = torch.load(next((workdir / "runs" / "PushT").iterdir()) / "last.pt", weights_only=True)
    assert ckpt["step"] == 6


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
                                  ["eval", "--policy", "vita", "--task", "PushT", "--episodes", "0"]])
def test_bad_option_values_exit_nonzero(workdir, capsys, argv):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error: argument --" in capsys.readouterr().err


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
    assert "results.csv is unreadable" in capsys.readouterr().err
    assert results.read_bytes() == garbage


def test_checkpoint_of_another_policy_or_task_is_refused(workdir, pusht_store_path, capsys):
    assert main(["train", *common(pusht_store_path), "--eval-every", "0"]) == 0
    ckpt = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    assert main(["eval", "--policy", "vita", "--task", "Can", "--checkpoint", str(ckpt)]) == 2
    assert "holds policy 'vita' for task 'PushT', not 'vita' for 'Can'" in capsys.readouterr().err
