"""`vita-bench rl --residual-over`: a residual SAC over a frozen tiny VITA trains, saves a checkpoint
naming its base, evaluates like any policy, and with scale 0 acts exactly as its base."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch
from helpers.cli import one_error_line

import vita_bench
from vita_bench.cli import main
from vita_bench.envs import make_env
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.policies import episode_memory
from vita_bench.rl.residual import ResidualEnv, load_base
from vita_bench.training.checkpoint import Checkpoint

QUICK = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
TINY_SAC = ["--set", "n_timesteps=64", "--set", "learning_starts=32", "--set", "batch_size=16",
            "--set", "buffer_size=1000", "--set", "policy_kwargs={net_arch: [16]}"]


@pytest.fixture(scope="module")
def residual_run(tmp_path_factory, vita_checkpoint):
    """A residual SAC trained 64 steps over the base, its directory and results store."""
    root = tmp_path_factory.mktemp("residual")
    results = root / "results.csv"
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over", str(vita_checkpoint), *TINY_SAC,
                 "--runs", str(root / "runs"), "--results", str(results), *QUICK]) == 0
    return next((root / "runs").glob("PushT/sb3-sac-residual-state-seed42-*")), results


# xdist_group: one worker trains the residual SAC of residual_run for these tests
@pytest.mark.xdist_group("residual_run")
def test_residual_sac_trains_saves_and_evaluates_naming_its_base(residual_run, vita_checkpoint, capsys):
    directory, results = residual_run
    assert {p.name for p in directory.iterdir()} >= {"model.zip", "progress.csv", "last.pt"}
    assert not (directory / "vecnormalize.pkl").exists()  # the base normalizes the residual's input
    base = Checkpoint.load(vita_checkpoint).run
    ckpt = Checkpoint.load(directory / "last.pt")
    rl = ckpt.run.rl
    assert (rl.source, rl.base_policy, rl.base_run_id) == ("residual", "vita", base.run_id)
    assert len(rl.base_sha256) == 16 and ckpt.config["residual_scale"] == 0.1 and ckpt.config["base"]
    assert all("base" not in key for key, _ in ckpt.run.overrides)
    capsys.readouterr()
    assert main(["eval", "--checkpoint", str(directory / "last.pt"), "--results", str(results), *QUICK]) == 0
    rows = pd.read_csv(results)
    assert rows.origin.tolist() == [f"sac-residual-over-vita-{base.run_id}"] * 2
    assert rows.run_id.tolist() == [ckpt.run.run_id] * 2 and rows.episodes.tolist() == [1, 1]
    board = results.with_name("leaderboard.csv")
    assert main(["leaderboard", "--results", str(results), "--out", str(board)]) == 0
    assert set(pd.read_csv(board).origin) == {f"sac-residual-over-vita-{base.run_id}"}


class ExecutedActions(gym.Wrapper):
    """Records the actions an environment is stepped with."""

    def __init__(self, env):
        super().__init__(env)
        self.actions = []

    def step(self, action):
        self.actions.append(np.asarray(action))
        return self.env.step(action)


def logged(predict, logs: list):
    """``predict`` that also appends each episode's actions to its own list in ``logs`` (in start order)."""
    def run(obs, generators):
        chunk = predict(obs, generators)
        memory = episode_memory.row_memories(1)[0]
        if "test_log" not in memory:
            memory["test_log"] = []
            logs.append(memory["test_log"])
        memory["test_log"].extend(chunk[0])
        return chunk
    return run


@pytest.mark.xdist_group("residual_run")
def test_a_zero_scale_residual_acts_exactly_as_its_base(residual_run, vita_checkpoint, tmp_path):
    """Scale 0: the base's very actions (in the task's bounds, where the environment would clip them),
    for any worker count, in evaluation, in the training environment and through load_policy (the
    base's queue and noise run as at evaluation)."""
    ckpt = Checkpoint.load(residual_run[0] / "last.pt")
    ckpt.config = {**ckpt.config, "residual_scale": 0.0}
    residual = ckpt.build_runner()
    base = Checkpoint.load(vita_checkpoint).build_runner()
    seed, episodes, alone, corrected = 11, 2, [], []
    result = run_episodes(logged(base.predict_actions, alone), "PushT", "state", episodes, seed, 1, "sync",
                          progress=False)
    assert result.lengths[0] > base.spec.n_action_steps > 1  # the queue is exercised
    run_episodes(logged(residual.predict_actions, corrected), "PushT", "state", episodes, seed, 2, "sync",
                 progress=False)
    space = make_env("PushT", render_pixels=False).action_space
    alone = [[np.clip(a, space.low, space.high) for a in actions] for actions in alone]
    for k, length in enumerate(result.lengths):  # the base's last chunk may reach past the episode's end
        assert len(corrected[k]) == length and np.array_equal(np.stack(corrected[k]), np.stack(alone[k][:length]))
    env = ExecutedActions(make_env("PushT", render_pixels=False))
    training = ResidualEnv(env, load_base(vita_checkpoint, "PushT", "state").residual_base(), scale=0.0)
    training.reset(seed=seed)
    rng = np.random.default_rng(0)
    for _ in range(3 * base.spec.n_action_steps):
        training.step(rng.uniform(-1, 1, 2).astype(np.float32))
    assert np.array_equal(np.stack(env.actions), np.stack(alone[0][:len(env.actions)]))
    # vita_bench.load_policy keeps the base's queue in its per-environment episode memory too
    zero = ckpt.save(tmp_path / "zero.pt")
    sequences = []
    for path in (vita_checkpoint, zero):
        policy, env = vita_bench.load_policy(path), make_env("PushT", render_pixels=False)
        obs, _ = env.reset(seed=seed)
        torch.manual_seed(0)  # load_policy draws inference noise from torch's global generator
        actions = []
        for _ in range(2 * base.spec.n_action_steps):
            actions.append(policy.predict(obs)[0])
            obs, *_ = env.step(actions[-1])
        sequences.append(np.stack(actions))
    assert np.array_equal(np.clip(sequences[0], space.low, space.high), sequences[1])


@pytest.mark.xdist_group("residual_run")
def test_a_residual_moves_the_action_by_at_most_its_scale_within_the_bounds(residual_run):
    base = Checkpoint.load(residual_run[0] / "last.pt").build_runner().policy.base
    low, high = base.low, base.high
    centre, half = (high + low) / 2, (high - low) / 2
    for residual in (torch.ones(1, 2), -torch.ones(1, 2), torch.tensor([[0.5, -0.25]])):
        assert torch.allclose(base.apply(centre[None], residual, 0.1), centre + 0.1 * half * residual)
        at_edge = base.apply(high[None], torch.ones(1, 2), 0.1)  # pushed past the bound: clipped to it
        assert torch.equal(at_edge, high[None])


@pytest.mark.parametrize("content", [None, "not a checkpoint"])
def test_a_bad_base_is_one_line(workdir, capsys, content):
    bad = workdir / "base.pt"
    if content is not None:
        bad.write_text(content)
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over", str(bad), *TINY_SAC, *QUICK]) == 2
    assert "--residual-over: checkpoint" in one_error_line(capsys)


@pytest.mark.xdist_group("residual_run")
def test_residual_input_errors_are_one_line(workdir, capsys, residual_run, vita_checkpoint):
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--set", "residual_scale=0.2", *QUICK]) == 2
    assert "give --residual-over" in one_error_line(capsys)
    assert main(["rl", "--algo", "sac", "--task", "CloseBox", "--residual-over", str(vita_checkpoint), *QUICK]) == 2
    assert "is a PushT policy" in one_error_line(capsys)
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over",
                 str(residual_run[0] / "last.pt"), *QUICK]) == 2
    assert "corrects an imitation policy" in one_error_line(capsys)


def test_periodic_checkpoints_are_saved_and_change_nothing(workdir):
    """checkpoint_every: evaluable checkpoints along the way, the same run (identity and weights)."""
    sac = ["rl", "--algo", "sac", "--task", "PushT", *TINY_SAC, *QUICK]
    assert main([*sac, "--run-dir", "plain"]) == 0
    assert main([*sac, "--set", "checkpoint_every=32", "--run-dir", "saving"]) == 0
    steps = sorted(int(p.name) for p in (workdir / "saving" / "checkpoints").iterdir())
    assert steps == [32, 64]
    middle = Checkpoint.load(workdir / "saving" / "checkpoints" / "32" / "checkpoint.pt")
    plain, saving = (Checkpoint.load(workdir / d / "last.pt") for d in ("plain", "saving"))
    assert middle.step == 32 and middle.run == plain.run == saving.run
    assert all(torch.equal(plain.model[k], saving.model[k]) for k in plain.model)
    assert not all(torch.equal(plain.model[k], middle.model[k]) for k in plain.model)
    assert main(["eval", "--checkpoint", str(workdir / "saving" / "checkpoints" / "32" / "checkpoint.pt"),
                 *QUICK]) == 0



def test_a_residual_td3_without_noise_trains_and_evaluates_as_its_own_origin(workdir, vita_checkpoint):
    """TD3 with ``action_noise: 0`` and a zeroed last layer: an exploration-free residual over the base."""
    assert main(["rl", "--algo", "td3", "--task", "PushT", "--residual-over", str(vita_checkpoint), *TINY_SAC,
                 "--set", "action_noise=0", "--set", "residual_init=zero", *QUICK]) == 0
    directory = next(workdir.glob("runs/PushT/sb3-td3-residual-state-seed42-*"))
    ckpt = Checkpoint.load(directory / "last.pt")
    assert ckpt.run.rl.algo == "td3" and ckpt.run.rl.source == "residual"
    base = Checkpoint.load(vita_checkpoint).run
    assert pd.read_csv(workdir / "results" / "results.csv").origin.tolist() == [f"td3-residual-over-vita-{base.run_id}"]
