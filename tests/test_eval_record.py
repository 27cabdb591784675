"""An evaluation's record is one unit: eval_info.json (and videos) are written before the row, a
failure leaves neither and a rerun records once; every row gets its eval_info.json (`vita-bench rl`
included); videos that cannot fit are refused before any work; a checkpoint with impossible
counters (step=-7) is refused, not evaluated and recorded."""

from __future__ import annotations

import json
from collections import namedtuple

import pandas as pd
import torch
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.evaluation.eval_info import evals_root

QUICK_EVAL = ["--episodes", "1", "--envs", "1", "--vectorization", "sync"]
RESULTS = "results/results.csv"


def _rows(workdir) -> pd.DataFrame:
    return pd.read_csv(workdir / RESULTS, dtype={"row_id": str})


def test_unwritable_eval_info_commits_no_row_and_a_rerun_records_once(workdir, pusht_store_path, capsys, monkeypatch):
    def full(path, write):
        raise UsageError(f"cannot write {path}: No space left on device")

    with monkeypatch.context() as patch:
        patch.setattr("vita_bench.evaluation.eval_info.atomic_write_dir", full)
        assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 2
        assert "No space left on device" in one_error_line(capsys)
    assert not (workdir / RESULTS).exists()  # no row without its eval_info.json
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0
    rows = _rows(workdir)
    assert len(rows) == 1
    info = json.loads((evals_root(workdir / RESULTS) / rows.row_id[0] / "eval_info.json").read_text())
    assert info["row_id"] == rows.row_id[0] and info["aggregated"]["n_episodes"] == 1


def test_a_failed_append_removes_the_eval_info_it_would_belong_to(workdir, pusht_store_path, capsys, monkeypatch):
    def refused(*args, **kwargs):
        raise UsageError("cannot write results/results.csv: No space left on device")

    monkeypatch.setattr("vita_bench.pipeline.append_result", refused)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 2
    one_error_line(capsys)
    root = evals_root(workdir / RESULTS)
    assert not root.exists() or not [p for p in root.iterdir() if not p.name.startswith(".")]


def test_videos_that_cannot_fit_are_refused_before_any_work(workdir, pusht_store_path, capsys, monkeypatch):
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr("shutil.disk_usage", lambda path: usage(10 * 2**20, 10 * 2**20 - 2**19, 2**19))
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL, "--videos", "2"]) == 2
    line = one_error_line(capsys)
    assert "--videos 2 of PushT may need about" in line and "MiB free" in line
    assert not (workdir / "runs").exists() and not (workdir / RESULTS).exists()


def test_every_rl_row_has_its_eval_info(workdir, capsys):
    tiny = ["--set", "n_envs=2", "--set", "n_steps=64", "--set", "batch_size=64", "--set", "n_epochs=1",
            "--set", "policy_kwargs={net_arch: [16], activation_fn: tanh}", "--set", "n_timesteps=128"]
    assert main(["rl", "--algo", "ppo", "--task", "PushT", *tiny, *QUICK_EVAL, "--quiet"]) == 0
    row_id = _rows(workdir).row_id[0]
    info = json.loads((evals_root(workdir / RESULTS) / row_id / "eval_info.json").read_text())
    assert info["row_id"] == row_id and info["policy"] == "sb3" and len(info["per_episode"]) == 1
    assert "eval_info.json in" in capsys.readouterr().out


def test_a_checkpoint_with_impossible_counters_is_refused(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 4, "--eval-every", "0")]) == 0
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    payload = torch.load(last, weights_only=True)
    edits = {"negative.pt": ({"step": -7}, "impossible step -7"),
             "best_after.pt": ({"best_step": 99, "best_success": 0.5, "best_episodes": 2}, "impossible best_step 99"),
             "rate.pt": ({"best_success": 1.5, "best_episodes": 2, "best_step": 1}, "impossible best_success 1.5"),
             "ranks.pt": ({"world_size": 0}, "impossible world_size 0")}
    for name, (changes, message) in edits.items():
        torch.save({**payload, **changes}, workdir / name)
        assert main(["eval", "--checkpoint", name, *QUICK_EVAL]) == 2, name
        line = one_error_line(capsys)
        assert f"checkpoint {name} is malformed" in line and message in line, line
    assert not (workdir / RESULTS).exists()  # nothing was evaluated and recorded
