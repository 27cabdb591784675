"""Run identity from demos to leaderboard: each command uses exactly the run its flags name."""

from __future__ import annotations

import dataclasses
import re

import pandas as pd
import pytest
import torch
from helpers.cli import TINY, one_error_line, vita_state
from helpers.stores import random_walk_store

from vita_bench import pipeline
from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS
from vita_bench.training import trainer
from vita_bench.training.checkpoint import FORMAT_VERSION, Checkpoint
from vita_bench.training.trainer import TrainOptions

QUICK_EVAL = ["--episodes", "2", "--envs", "2", "--vectorization", "sync"]


def test_seed_loop_gives_three_runs_and_one_row_with_three_seeds(workdir, pusht_store_path):
    for seed in ("0", "1", "2"):
        assert main(["eval", *vita_state(pusht_store_path, 3, "--seed", seed), *QUICK_EVAL]) == 0
    # differing only in an override, or only in the budget: separate configurations
    assert main(["eval", *vita_state(pusht_store_path, 3, "--set", "lr=3e-4"), *QUICK_EVAL]) == 0
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 0

    runs = sorted(p.name for p in (workdir / "runs" / "PushT").iterdir())
    assert len(runs) == 5 and all((workdir / "runs" / "PushT" / r / "last.pt").exists() for r in runs)
    results = pd.read_csv(workdir / "results" / "results.csv")
    assert list(results.columns) == RESULT_COLUMNS
    seeds = {Checkpoint.load(workdir / "runs" / "PushT" / r / "last.pt").run.seed for r in runs}
    assert seeds == {0, 1, 2, 42}
    assert results.run_id.nunique() == 5 and sorted(results.seed[:3]) == [0, 1, 2]

    assert main(["leaderboard"]) == 0
    board = pd.read_csv(workdir / "results" / "leaderboard.csv")
    assert sorted(board.seeds) == [1, 1, 3]
    three = board[board.seeds == 3].iloc[0]
    assert three.seed_list == "0 1 2" and three.steps == 3 and three.episodes_per_seed == 2
    # PushT's CPU state recipe sets action_frame=relative, which the identity names like any --set
    assert set(board.overrides.fillna("")) == {"action_frame=relative flow_layers=1 latent_dim=32 state_hidden_dim=32",
                                               "action_frame=relative flow_layers=1 latent_dim=32 lr=0.0003 "
                                               "state_hidden_dim=32"}


def test_reevaluating_a_run_does_not_retrain_and_counts_once(workdir, pusht_store_path, capsys):
    args = ["eval", *vita_state(pusht_store_path, 3), *QUICK_EVAL]
    assert main(args) == 0
    assert "training it for 3 steps" in capsys.readouterr().out
    assert main(args) == 0
    assert "training" not in capsys.readouterr().out
    results = pd.read_csv(workdir / "results" / "results.csv")
    assert len(results) == 2 and results.run_id.nunique() == 1
    assert results.success_rate.nunique() == 1  # the same checkpoint and seeds give the same result
    assert main(["leaderboard"]) == 0
    assert pd.read_csv(workdir / "results" / "leaderboard.csv").seeds.tolist() == [1]


def test_spellings_of_one_value_are_one_run():
    a = pipeline.plan_run("PushT", "vita", "state", "cpu", {"lr": "1e-3", "latent_dim": "64"})
    b = pipeline.plan_run("PushT", "vita", "state", "cpu", {"lr": "0.001", "latent_dim": "64"})
    default = pipeline.plan_run("PushT", "vita", "state", "cpu", {"lr": "1e-3"})  # the cpu preset's own lr
    assert a.spec == b.spec and a.spec.run_id == b.spec.run_id
    assert default.spec.overrides == (("action_frame", "relative"),)  # only the task's CPU state recipe's setting
    assert default.spec.run_id != a.spec.run_id
    seed1 = dataclasses.replace(a.spec, seed=1)
    assert seed1.config_id == a.spec.config_id and seed1.run_id != a.spec.run_id


def test_per_episode_rows_recompute_the_summary(workdir, pusht_store_path):
    assert main(["eval", *vita_state(pusht_store_path, 2), "--episodes", "3", "--envs", "2",
                 "--vectorization", "sync"]) == 0
    row = pd.read_csv(workdir / "results" / "results.csv").iloc[0]
    episodes = pd.read_csv(workdir / "results" / "results_episodes.csv")
    assert list(episodes.columns) == EPISODE_COLUMNS
    assert (episodes.row_id == row.row_id).all() and episodes.seed.tolist() == [100000, 100001, 100002]
    assert episodes.success.sum() == row.successes and episodes.metric.mean() == pytest.approx(row.metric_mean)
    assert episodes.length.mean() == pytest.approx(row.mean_episode_length)


def test_image_eval_after_a_state_run_makes_image_demos(workdir, capsys):
    small = ["--demo-episodes", "2", "--steps", "2", "--episodes", "1", "--envs", "1", "--vectorization", "sync",
             "--demo-workers", "1", *TINY]
    assert main(["eval", "--policy", "vita", "--task", "PushT", "--obs", "state", *small]) == 0
    assert (workdir / "data" / "PushT" / "demos-2ep-seed0-state.zarr").exists()
    assert main(["eval", "--policy", "vita", "--task", "PushT", *small]) == 0  # image mode
    out = capsys.readouterr().out
    assert "generating 2 scripted PushT episodes (seeds from 0, with images)" in out
    assert main(["eval", "--policy", "vita", "--task", "PushT", "--obs", "state", "--seed", "1", *small]) == 0
    assert "generating" not in capsys.readouterr().out  # the image store serves a state run too
    assert pd.read_csv(workdir / "results" / "results.csv").obs_mode.tolist() == ["state", "image", "state"]


def test_bad_set_value_fails_before_any_demo_is_generated(workdir, capsys):
    assert main(["eval", "--policy", "vita", "--task", "PushT", "--set", "variant=foo"]) == 2
    assert "bad value 'foo' for variant; valid values: mlp, grid" in one_error_line(capsys)
    assert main(["train", "--policy", "dp", "--task", "PushT", "--set", "num_inference_steps=0"]) == 2
    assert "num_inference_steps" in one_error_line(capsys)
    assert not (workdir / "data").exists() and not (workdir / "runs").exists()


def _tiny_run(store_path, steps=20):
    return pipeline.plan_run("PushT", "vita", "state", "cpu", {"latent_dim": "32", "flow_layers": "1",
                             "decoder_blocks": "1", "state_hidden_dim": "32"}, seed=3, steps=steps, batch_size=8,
                             demos_path=store_path)


OPTIONS = TrainOptions(eval_every=5, eval_episodes=2, checkpoint_every=10, log_every=5)
SYNC = pipeline.Execution(envs=2, vectorization="sync", progress=False)


def test_resumed_run_is_bitwise_the_uninterrupted_run(tmp_path, pusht_store_path, monkeypatch):
    whole = pipeline.train_run(_tiny_run(pusht_store_path), tmp_path, tmp_path, OPTIONS, SYNC, tmp_path / "whole")

    save = Checkpoint.save

    def killed_after_step_10(self, path):
        save(self, path)
        if path.name == "last.pt" and self.step == 10:
            raise KeyboardInterrupt

    monkeypatch.setattr(trainer.Checkpoint, "save", killed_after_step_10)
    with pytest.raises(KeyboardInterrupt):
        pipeline.train_run(_tiny_run(pusht_store_path), tmp_path, tmp_path, OPTIONS, SYNC, tmp_path / "split")
    monkeypatch.setattr(trainer.Checkpoint, "save", save)
    resumed = pipeline.train_run(_tiny_run(pusht_store_path), tmp_path, tmp_path, OPTIONS, SYNC, tmp_path / "split")
    assert resumed.trained == 10 and whole.trained == 20

    a, b = Checkpoint.load(whole.last), Checkpoint.load(resumed.last)
    for key in a.model:
        assert torch.equal(a.model[key], b.model[key]), key
    for key in a.ema["model"]:
        assert torch.equal(a.ema["model"][key], b.ema["model"][key]), key
    assert a.best_success == b.best_success and a.best_step == b.best_step
    log = pd.read_csv(tmp_path / "split" / "train_log.csv")
    assert log.step.tolist() == [5, 10, 15, 20]
    assert log.loss.tolist() == pd.read_csv(tmp_path / "whole" / "train_log.csv").loss.tolist()


def test_periodic_evaluation_leaves_the_training_stream_alone(tmp_path, pusht_store_path):
    run = _tiny_run(pusht_store_path, 10)

    def greedy_eval(runner):  # as a plugin that draws torch's global generator at inference
        torch.rand(1000)
        return trainer.PeriodicResult(0.5, 2, {"coverage": 0.25})

    evaluated = trainer.train(run.spec, run.config, run.store, tmp_path / "a", OPTIONS, periodic_eval=greedy_eval,
                              progress=False)
    silent = trainer.train(run.spec, run.config, run.store, tmp_path / "b", dataclasses.replace(OPTIONS, eval_every=0),
                           progress=False)
    a, b = Checkpoint.load(evaluated.last), Checkpoint.load(silent.last)
    assert all(torch.equal(a.model[k], b.model[k]) for k in a.model)
    assert evaluated.best is not None and silent.best is None


@pytest.mark.parametrize("policy, overrides", [
    ("fm", ["--set", "hidden_dim=32", "--set", "num_layers=1", "--set", "num_heads=4", "--set", "state_hidden_dim=32"]),
    ("dp", ["--set", "down_dims=16,32", "--set", "step_embed_dim=16", "--set", "state_hidden_dim=32",
            "--set", "num_inference_steps=4"]),
])
def test_stochastic_policies_do_not_depend_on_the_worker_count(workdir, pusht_store_path, policy, overrides):
    common = ["--policy", policy, "--task", "PushT", "--obs", "state", "--demos-path", str(pusht_store_path),
              "--preset", "cpu", *overrides, "--steps", "2", "--batch-size", "8", "--quiet", "--episodes", "4",
              "--vectorization", "sync"]
    for envs in ("1", "4"):
        assert main(["eval", *common, "--envs", envs]) == 0
    episodes = pd.read_csv(workdir / "results" / "results_episodes.csv")
    one, four = (g.sort_values("episode") for _, g in episodes.groupby("row_id", sort=False))
    assert one.metric.nunique() > 1  # the episodes differ, so equality below is not vacuous
    assert one.success.tolist() == four.success.tolist() and one.metric.tolist() == four.metric.tolist()
    assert one.length.tolist() == four.length.tolist()


def test_checkpoint_version_and_resume_mismatches_give_one_line(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 2, "--eval-every", "0")]) == 0
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"

    payload = torch.load(last, weights_only=True)
    for version, word in ((FORMAT_VERSION + 1, "newer"), (1, "older")):
        torch.save({**payload, "format_version": version}, workdir / "other.pt")
        assert main(["eval", "--checkpoint", "other.pt", *QUICK_EVAL]) == 2
        assert re.search(rf"format version {version} \({word}\); this vita-bench .* reads version {FORMAT_VERSION}",
                         one_error_line(capsys))
    torch.save({**payload, "step": "ten"}, workdir / "edited.pt")
    assert main(["eval", "--checkpoint", "edited.pt", *QUICK_EVAL]) == 2
    assert "is malformed: step is a str" in one_error_line(capsys)

    # another run's checkpoint in --run-dir
    assert main(["train", *vita_state(pusht_store_path, 3, "--run-dir", str(last.parent))]) == 2
    line = one_error_line(capsys)
    assert "belongs to another run" in line and "differs in steps" in line
    # the same flags on another demo store
    other = workdir / "other.zarr"
    random_walk_store(seed=5).save(other)
    args = ["train", "--policy", "vita", "--task", "PushT", "--obs", "state", "--demos-path", str(other), *TINY,
            "--steps", "2", "--run-dir", str(last.parent)]
    assert main(args) == 2
    line = one_error_line(capsys)
    assert "belongs to another run" in line and "differs in demos" in line


def test_a_checkpoint_saved_before_a_config_field_existed_still_resumes(workdir, pusht_store_path):
    from vita_bench.policies.registry import load_policy_class
    from vita_bench.training.checkpoint import config_from_dict
    from vita_bench.training.trainer import check_resumable

    assert main(["train", *vita_state(pusht_store_path, 2, "--eval-every", "0")]) == 0
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    ckpt = Checkpoint.load(last)
    config = config_from_dict(load_policy_class("vita").config_class, ckpt.config)
    earlier = {k: v for k, v in ckpt.config.items() if k not in ("frozen_backbone", "trunk_pretrain_steps")}
    check_resumable(dataclasses.replace(ckpt, config=earlier), ckpt.run, config, ckpt.demo_fingerprint, ckpt.stats,
                    last.parent)  # the fields it lacks are at their defaults now: the same config
    with pytest.raises(UsageError, match=r"with another policy config \(lr=0.5 there, 0.001 now\)"):
        check_resumable(dataclasses.replace(ckpt, config={**earlier, "lr": 0.5}), ckpt.run, config,
                        ckpt.demo_fingerprint, ckpt.stats, last.parent)


def test_a_complete_run_trained_before_its_preset_changed_is_refused_not_reused(workdir, pusht_store_path,
                                                                               monkeypatch, capsys):
    """A run's identity names its preset, not what the preset sets: a checkpoint trained before the
    preset changed has the same name, and is refused in one line instead of evaluated as the new one."""
    from vita_bench.policies.registry import load_policy_class

    assert main(["eval", *vita_state(pusht_store_path, 2), *QUICK_EVAL]) == 0
    results = pd.read_csv(workdir / "results" / "results.csv")
    config_class = load_policy_class("vita").config_class
    monkeypatch.setitem(config_class.presets, "cpu", {**config_class.presets["cpu"], "lr": 0.5})
    assert main(["eval", *vita_state(pusht_store_path, 2), *QUICK_EVAL]) == 2
    line = one_error_line(capsys)
    assert "was trained under this run's name with another policy config (lr=" in line and "0.5 now" in line
    pd.testing.assert_frame_equal(pd.read_csv(workdir / "results" / "results.csv"), results)  # nothing lost


def test_eval_checkpoint_infers_and_checks_policy_task_and_obs(workdir, pusht_store_path, capsys):
    assert main(["train", *vita_state(pusht_store_path, 2, "--eval-every", "0")]) == 0
    last = next((workdir / "runs" / "PushT").iterdir()) / "last.pt"
    assert main(["eval", "--checkpoint", str(last), *QUICK_EVAL, "--quiet"]) == 0
    for flag, value in (("--task", "Can"), ("--policy", "fm"), ("--obs", "image")):
        assert main(["eval", "--checkpoint", str(last), flag, value, *QUICK_EVAL]) == 2
        assert f"{flag} {value} contradicts it" in one_error_line(capsys)
    # flags that name or train a run cannot apply to a file that already is one: refused, not ignored
    for extra in (["--set", "lr=0.5"], ["--preset", "paper"], ["--steps", "9"], ["--seed", "7"],
                  ["--batch-size", "4"], ["--eval-every", "5"], ["--demos-path", "x.zarr"]):
        assert main(["eval", "--checkpoint", str(last), *extra, *QUICK_EVAL]) == 2
        assert f"{extra[0]} cannot apply with --checkpoint FILE" in one_error_line(capsys)
    assert main(["eval", "--checkpoint", str(last), "--set", "lr=1", "--seed", "3", *QUICK_EVAL]) == 2
    assert "--seed, --set cannot apply" in one_error_line(capsys)
    row = pd.read_csv(workdir / "results" / "results.csv").iloc[0]
    assert row.eval_checkpoint == "file" and row.checkpoint_step == 2 and len(row.checkpoint_sha256) == 16


def test_best_checkpoint_is_evaluated_on_request(workdir, pusht_store_path, capsys):
    args = vita_state(pusht_store_path, 4, "--eval-every", "2", "--eval-episodes", "2", "--envs", "2",
                      "--vectorization", "sync")
    assert main(["train", *args]) == 0
    assert main(["eval", *args, "--best", "--episodes", "2"]) == 0
    row = pd.read_csv(workdir / "results" / "results.csv").iloc[0]
    assert row.eval_checkpoint == "best" and row.checkpoint.endswith("best.pt") and row.best_success_step in (2, 4)
    assert row.checkpoint.startswith(str(workdir.resolve() / "runs" / "PushT") + "/")  # absolute: found from any cwd
    assert main(["eval", *vita_state(pusht_store_path, 2, "--eval-every", "0"), "--best"]) == 2
    assert "has no best.pt" in one_error_line(capsys)
    assert main(["eval", "--checkpoint", row.checkpoint, "--best"]) == 2
    assert "either --best with the run's flags or --checkpoint FILE" in one_error_line(capsys)


@pytest.mark.parametrize("fmt, marker", [("md", "| task"), ("tex", "\\begin{tabular}")])
def test_leaderboard_formats(workdir, pusht_store_path, fmt, marker):
    assert main(["eval", *vita_state(pusht_store_path, 2), *QUICK_EVAL]) == 0
    assert main(["leaderboard", "--format", fmt]) == 0
    text = (workdir / "results" / f"leaderboard.{fmt}").read_text()
    assert marker in text and "PushT" in text
