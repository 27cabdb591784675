"""The relative action frame (``action_frame=relative``): its statistics, the runner's shift of chunks
into offsets and back into the task's units, its refusals, and a tiny run that trains, is checked on
a second call (resume check) and evaluates with it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line, vita_state

from vita_bench.cli import main
from vita_bench.datasets import action_frame
from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.pipeline import plan_run
from vita_bench.policies.runner import build_runner
from vita_bench.training.checkpoint import Checkpoint
from vita_bench.training.statistics import run_stats

TINY = {"latent_dim": "32", "flow_layers": "1", "decoder_blocks": "1", "state_hidden_dim": "32"}


def all_windows(store: EpisodeStore) -> dict[str, np.ndarray]:
    sampler = WindowSampler(store, "state", 16, 8)
    return sampler.batch(np.arange(len(sampler)))


def test_statistics_are_those_of_every_windows_offsets(pusht_store_path, monkeypatch):
    monkeypatch.setattr(action_frame, "_ROWS_PER_PASS", 7)  # several passes over the 3-episode store
    store = EpisodeStore.load(pusht_store_path)
    stats = action_frame.relative_action_stats(store, "state", 16, 8, (0, 1))
    windows = all_windows(store)
    offsets = (windows["action"] - windows["state"][:, None, :2]).reshape(-1, 2).astype(np.float64)
    for field, value in (("mean", offsets.mean(0)), ("std", offsets.std(0)), ("min", offsets.min(0)),
                         ("max", offsets.max(0))):
        np.testing.assert_allclose(stats[field], value, rtol=1e-9, atol=1e-9)
    # offsets from the agent spread less than the absolute targets over the workspace
    assert max(stats["std"]) < min(store.attrs["stats"]["action"]["std"])


def relative_runner(store_path):
    run = plan_run("PushT", "vita", "state", "cpu", {**TINY, "action_frame": "relative"}, demos_path=store_path)
    stats = run_stats(run.store, run.spec, run.config)
    return build_runner("vita", "PushT", "state", stats, config=run.config), run, stats


def test_runner_trains_on_offsets_and_acts_in_the_tasks_units(pusht_store_path):
    runner, run, stats = relative_runner(pusht_store_path)
    mean, std = (np.asarray(stats[action_frame.RELATIVE_STATS_KEY][k], dtype=np.float32) for k in ("mean", "std"))
    windows = all_windows(run.store)
    batch = {k: v[:5] for k, v in windows.items()}
    agent = batch["state"][:, None, :2]
    np.testing.assert_allclose(runner.training_batch(batch)["action"].numpy(),
                               (batch["action"] - agent - mean) / std, rtol=1e-4, atol=1e-5)
    # a policy predicting the normalized zero chunk moves by the mean offset from where the agent is
    runner.policy.predict_chunk = lambda obs: torch.zeros(len(obs["state"]), 16, 2)
    actions = runner.predict_actions({"state": batch["state"]})
    assert actions.shape == (5, 8, 2)
    np.testing.assert_allclose(actions, np.broadcast_to(agent + mean, (5, 8, 2)), rtol=1e-5, atol=1e-3)


def test_absolute_frame_is_unchanged(pusht_store_path):
    run = plan_run("PushT", "vita", "state", "cpu", {**TINY, "action_frame": "absolute"}, demos_path=pusht_store_path)
    stats = run_stats(run.store, run.spec, run.config)
    assert stats is run.store.attrs["stats"] and run.config.action_frame == "absolute"
    runner = build_runner("vita", "PushT", "state", stats, config=run.config)
    runner.policy.predict_chunk = lambda obs: torch.zeros(len(obs["state"]), 16, 2)
    state = all_windows(run.store)["state"][:3]
    np.testing.assert_allclose(runner.predict_actions({"state": state}),
                               np.broadcast_to(np.asarray(stats["action"]["mean"]), (3, 8, 2)), rtol=1e-5)


def test_a_checkpoint_carries_the_frame_and_its_statistics(pusht_store_path):
    runner, run, stats = relative_runner(pusht_store_path)
    ckpt = Checkpoint(run=run.spec, config=dataclasses.asdict(run.config), stats=stats, model=runner.state_dict(), step=0)
    restored = ckpt.build_runner(use_ema=False)
    assert restored.action_reference == (0, 1)
    state = all_windows(run.store)["state"][:2]
    np.testing.assert_allclose(restored.predict_actions({"state": state}), runner.predict_actions({"state": state}),
                               rtol=1e-6)
    without = {k: v for k, v in stats.items() if k != action_frame.RELATIVE_STATS_KEY}
    with pytest.raises(UsageError, match="relative chunks"):
        dataclasses.replace(ckpt, stats=without).build_runner(use_ema=False)


def test_tasks_with_delta_actions_refuse_it():
    with pytest.raises(UsageError, match="Square's are not.*PushT"):
        plan_run("Square", "vita", "state", "cpu", {"action_frame": "relative"})
    with pytest.raises(UsageError, match="valid values: absolute, relative"):
        plan_run("PushT", "vita", "state", "cpu", {"action_frame": "offsets"})


def test_task_spec_checks_its_reference():
    with pytest.raises(ValueError, match="one agent_pos index"):
        dataclasses.replace(get_task("PushT"), action_reference=(0,))
    with pytest.raises(ValueError, match="one agent_pos index"):
        dataclasses.replace(get_task("PushT"), action_reference=(0, 2))


def test_cli_trains_checks_and_evaluates_a_relative_run(pusht_store_path, tmp_path, capsys):
    flags = [*vita_state(pusht_store_path, 2, "--set", "action_frame=relative"), "--runs", str(tmp_path / "runs")]
    assert main(["train", *flags, "--eval-every", "0"]) == 0
    (last,) = (tmp_path / "runs").glob("PushT/vita-state-cpu-*/last.pt")
    assert action_frame.RELATIVE_STATS_KEY in Checkpoint.load(last).stats
    assert main(["train", *flags, "--eval-every", "0"]) == 0  # the resume check: same config, same statistics
    assert "nothing left to train" in capsys.readouterr().out
    assert main(["eval", *flags, "--episodes", "1", "--envs", "1", "--vectorization", "sync",
                 "--results", str(tmp_path / "results.csv")]) == 0
    assert main(["train", "--policy", "vita", "--task", "Can", "--obs", "state", "--set", "action_frame=relative",
                 "--steps", "1", "--quiet"]) == 2
    assert "Can's are not" in one_error_line(capsys)
