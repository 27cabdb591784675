"""The residual recipe's parts (`vita-bench rl --residual-over` hyperparameters): the bound, the
exploration schedule, the demo-seeded replay buffer, the critic warm-up, the actor anchor, the sparse reward, and
that each is part of the run's identity while a repeated or resumed run is the same run."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from helpers.cli import one_error_line
from test_rl import SucceedsAtStep3

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import make_env
from vita_bench.envs.dense_rewards import SparseSuccess, shape_reward
from vita_bench.errors import UsageError
from vita_bench.rl.agent import residual_agent_class, zero_final_layer
from vita_bench.rl.demo_buffer import DemoSeededReplayBuffer, residual_transitions
from vita_bench.rl.exploration import ExplorationSchedule
from vita_bench.rl.residual import ResidualEnv, load_base
from vita_bench.rl.train import RLRun, plan_rl
from vita_bench.training.checkpoint import Checkpoint

QUICK = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
TINY = ["--set", "n_timesteps=96", "--set", "learning_starts=32", "--set", "batch_size=16", "--set", "buffer_size=1000",
        "--set", "policy_kwargs={net_arch: [16]}", "--set", "reward=sparse", "--set", "hold_success=false"]
RECIPE = ["--set", "residual_scale=0.05", "--set", "exploration_ramp=48", "--set", "demo_episodes=2",
          "--set", "critic_warmup=20", "--set", "residual_init=zero"]


def residual_env(vita_checkpoint, scale: float, reward: str = "sparse", penalty: float = 0.0) -> ResidualEnv:
    raw = shape_reward(make_env("PushT", render_pixels=False), "PushT", reward)
    return ResidualEnv(raw, load_base(vita_checkpoint, "PushT", "state").residual_base(), scale, penalty)


class ExecutedActions:
    """Wraps ``env.step`` of the innermost task environment to record the actions it executes."""

    def __init__(self, env):
        self.actions, inner = [], env.unwrapped
        step = inner.step

        def record(action):
            self.actions.append(np.asarray(action, np.float64).copy())
            return step(action)
        inner.step = record


def test_the_bounded_residual_never_leaves_its_bound(vita_checkpoint):
    """Whatever the residual outputs (beyond [-1, 1], infinite), the executed action is within
    scale * half_range of the base's (in the task's bounds: a base may predict past them) and
    within the task's bounds."""
    base = load_base(vita_checkpoint, "PushT", "state").residual_base()
    low, high = base.low.double(), base.high.double()
    half, scale = (high - low) / 2, 0.05
    rng = np.random.default_rng(0)
    bases = torch.as_tensor(rng.uniform(low.numpy(), high.numpy(), (256, 2)), dtype=torch.float32)
    bases[:8] = base.high  # at the edge: the bound and the task's bounds together
    residuals = torch.as_tensor(rng.normal(0, 100, (256, 2)), dtype=torch.float32)
    residuals[:4] = torch.tensor([float("inf"), -float("inf")])
    executed = base.apply(bases, residuals, scale).double()
    slack = 1e-4 * half  # float32 rounding of pixel-sized values
    assert torch.all((executed - bases.double()).abs() <= scale * half + slack)
    assert torch.all(executed >= low) and torch.all(executed <= high)
    assert torch.any((executed - bases.double()).abs() > 0.9 * scale * half)  # the bound is reached, not tiny

    env = residual_env(vita_checkpoint, scale)
    executed_env = ExecutedActions(env)
    env.reset(seed=3)
    for k in range(24):
        base_action = torch.minimum(torch.maximum(env._base_action[0].double(), low), high)
        env.step(np.full(2, (-1) ** k * 50.0, np.float32))  # far outside [-1, 1]
        moved = torch.as_tensor(executed_env.actions[-1]) - base_action
        assert torch.all(moved.abs() <= scale * half + slack)


def test_the_schedule_probability_at_given_steps():
    schedule = ExplorationSchedule(ramp=1000)
    assert [schedule.probability(s) for s in (0, 250, 500, 1000, 5000)] == [0.0, 0.25, 0.5, 1.0, 1.0]
    assert ExplorationSchedule().probability(0) == 1.0 and not ExplorationSchedule().active
    draws = schedule.draw(250, 20000, np.random.default_rng(0))
    assert abs(draws.mean() - 0.25) < 0.02
    assert not schedule.draw(0, 100, np.random.default_rng(0)).any()
    assert schedule.draw(1000, 100, np.random.default_rng(0)).all()
    for bad in (dict(ramp=-1), dict(ramp=1.5), dict(ramp=10, unit="epoch")):
        with pytest.raises(UsageError, match="exploration_"):
            ExplorationSchedule(**bad)


def tiny_agent(vita_checkpoint, ramp: int, unit: str = "episode", critic_warmup: int = 0, **kwargs):
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(lambda: residual_env(vita_checkpoint, 0.05), n_envs=1, seed=0)
    model = residual_agent_class("sac")("MlpPolicy", venv, seed=0, learning_starts=16, batch_size=16,
                                        buffer_size=1000, policy_kwargs={"net_arch": [16]}, **kwargs)
    model.configure_residual(ExplorationSchedule(ramp, unit), critic_warmup, seed=0)
    return model


@pytest.mark.parametrize("unit", ["episode", "step"])
def test_the_schedule_gates_the_residual_and_the_buffer_stores_what_acted(vita_checkpoint, unit):
    """Far from the ramp's end the residual never acts: the buffer holds zero residuals; without a
    schedule it always acts; a ramp of one step: not at step 0 (probability 0), then at every step."""
    never = tiny_agent(vita_checkpoint, ramp=10**9, unit=unit).learn(48)
    assert never.replay_buffer.pos == 48 and not never.replay_buffer.actions[:48].any()
    always = tiny_agent(vita_checkpoint, ramp=0, unit=unit).learn(48)
    assert (always.replay_buffer.actions[:48] != 0).all()
    if unit == "step":
        ramped = tiny_agent(vita_checkpoint, ramp=1, unit=unit).learn(48).replay_buffer.actions
        assert not ramped[0].any() and (ramped[1:48] != 0).all()


@pytest.mark.parametrize("algo", ["sac", "td3"])
def test_a_zero_initialized_residual_starts_at_the_bases_actions(vita_checkpoint, algo):
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(lambda: residual_env(vita_checkpoint, 0.05), n_envs=1, seed=0)
    model = residual_agent_class(algo)("MlpPolicy", venv, seed=0, buffer_size=100, policy_kwargs={"net_arch": [16]})
    obs = np.random.default_rng(0).normal(0, 3, (64, *venv.observation_space.shape)).astype(np.float32)
    assert np.abs(model.predict(obs, deterministic=True)[0]).max() > 1e-3  # SB3's own initialization
    zero_final_layer(model, algo)
    assert not model.predict(obs, deterministic=True)[0].any()
    if algo == "td3":
        assert np.array_equal(model.actor_target(torch.as_tensor(obs)).detach().numpy(), np.zeros((64, 2)))


def test_the_critic_warmup_moves_the_critic_and_not_the_actor(vita_checkpoint):
    model = tiny_agent(vita_checkpoint, ramp=0, critic_warmup=10**9).learn(48)
    fresh = tiny_agent(vita_checkpoint, ramp=0, critic_warmup=10**9)
    assert model._n_updates > 0
    for name, value in fresh.actor.state_dict().items():
        assert torch.equal(value, model.actor.state_dict()[name]), name
    assert model.log_ent_coef.item() == fresh.log_ent_coef.item()
    assert not all(torch.equal(v, model.critic.state_dict()[k]) for k, v in fresh.critic.state_dict().items())
    moved = tiny_agent(vita_checkpoint, ramp=0, critic_warmup=5).learn(48)  # past its warm-up the actor learns
    assert not all(torch.equal(v, moved.actor.state_dict()[k]) for k, v in fresh.actor.state_dict().items())


def tiny_td3(vita_checkpoint, actor_anchor: float = 0.0):
    from stable_baselines3.common.env_util import make_vec_env

    venv = make_vec_env(lambda: residual_env(vita_checkpoint, 0.05, reward="env"), n_envs=1, seed=0)
    model = residual_agent_class("td3")("MlpPolicy", venv, seed=0, learning_starts=16, batch_size=16, buffer_size=1000,
                                        policy_delay=1, policy_kwargs={"net_arch": [16]})
    model.configure_residual(ExplorationSchedule(), 0, seed=0, actor_anchor=actor_anchor)
    zero_final_layer(model, "td3")
    return model


def test_the_actor_anchor_is_td3_bc_objective_and_holds_the_residual_near_zero(vita_checkpoint):
    """The actor's objective becomes Q / mean|Q| - anchor * mean(r^2); the critic's own forward (its
    loss and target) is unchanged; from a zero residual, a strong anchor keeps it near 0, the base."""
    plain, anchored = tiny_td3(vita_checkpoint), tiny_td3(vita_checkpoint, actor_anchor=2.0)
    obs = torch.as_tensor(np.random.default_rng(0).normal(0, 3, (32, *plain.observation_space.shape)), dtype=torch.float32)
    actions = torch.rand(32, 2) * 2 - 1
    q = plain.critic.q1_forward(obs, actions)
    expected = q / q.abs().mean() - 2.0 * actions.pow(2).mean(dim=1, keepdim=True)
    assert torch.allclose(anchored.critic.q1_forward(obs, actions), expected)
    assert torch.equal(anchored.critic(obs, actions)[0], q)  # same seed, same weights: the critic's Q as before
    plain.learn(300)
    held = tiny_td3(vita_checkpoint, actor_anchor=100.0).learn(300)
    states = plain.replay_buffer.observations[:300, 0]
    drift = [np.abs(m.predict(states, deterministic=True)[0]).mean() for m in (plain, held)]
    assert drift[1] < 0.5 * drift[0], drift


def test_the_demo_seeded_buffer_holds_the_demos_and_samples_them_half_the_time(vita_checkpoint, pusht_store_path):
    store = EpisodeStore.load(pusht_store_path)
    episodes = [store.episode(i) for i in range(2)]
    base, scale = load_base(vita_checkpoint, "PushT", "state").residual_base(), 0.05
    demos = residual_transitions(episodes, base, scale, "sparse")
    steps = [len(e["action"]) for e in episodes]
    assert len(demos) == sum(steps)
    # the first demo replayed in the residual's own environment view gives the same observations
    first = episodes[0]
    state = torch.as_tensor(np.concatenate([first["agent_pos"], first["environment_state"]], axis=1))
    from vita_bench.policies.noise import episode_generator

    memory, generator = {}, episode_generator(0)
    base_actions = torch.cat([base.next_actions(state[t:t + 1], [memory], [generator]) for t in range(len(state))])
    np.testing.assert_allclose(demos.observations[:steps[0]], base.residual_input(state, base_actions).numpy())
    half = ((base.high - base.low) / 2).numpy()
    expected = np.clip((first["action"] - base_actions.numpy()) / (scale * half), -1, 1)
    np.testing.assert_allclose(demos.actions[:steps[0]], expected, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(demos.next_observations[:steps[0] - 1], demos.observations[1:steps[0]])
    ends = np.cumsum(steps) - 1
    assert demos.dones[ends].tolist() == [1.0, 1.0] and demos.dones.sum() == 2
    assert demos.rewards[ends].tolist() == [1.0, 1.0] and demos.rewards.sum() == 2
    assert 0.0 <= demos.within_bound <= 1.0

    env = residual_env(vita_checkpoint, scale)
    buffer = DemoSeededReplayBuffer(100, env.observation_space, env.action_space, device="cpu", demos=demos)
    assert buffer.demos is demos
    online = np.full(env.observation_space.shape, 7.0, np.float32)  # recognisable online rows
    for _ in range(10):
        buffer.add(online[None], online[None], np.zeros((1, 2), np.float32), np.zeros(1), np.zeros(1), [{}])
    np.random.seed(0)
    batch = buffer.sample(32)
    from_online = (batch.observations == 7.0).all(dim=1)
    assert from_online.sum() == 16 and from_online[:16].all()
    demo_rows = {tuple(r) for r in demos.observations.round(5).tolist()}
    assert all(tuple(r) in demo_rows for r in batch.observations[16:].numpy().round(5).tolist())
    with pytest.raises(UsageError, match="demo_ratio"):
        DemoSeededReplayBuffer(100, env.observation_space, env.action_space, demos=demos, demo_ratio=1.0)
    with pytest.raises(UsageError, match="records no rewards"):
        residual_transitions(episodes, base, scale, "env")


def test_the_residual_penalty_charges_the_mean_square_online_and_in_the_demos(vita_checkpoint, pusht_store_path):
    plain, charged = (residual_env(vita_checkpoint, 0.05, "env", penalty) for penalty in (0.0, 0.5))
    residuals = np.random.default_rng(0).uniform(-3, 3, (12, 2)).astype(np.float32)  # beyond [-1, 1] too
    for env in (plain, charged):
        env.reset(seed=5)
    for r in residuals:
        (_, free, *_), (_, paid, *_) = plain.step(r), charged.step(r)
        assert paid == pytest.approx(free - 0.5 * np.mean(np.clip(r, -1, 1) ** 2), abs=1e-6)

    store = EpisodeStore.load(pusht_store_path)
    episodes = [store.episode(i) for i in range(2)]
    base = load_base(vita_checkpoint, "PushT", "state").residual_base()
    free = residual_transitions(episodes, base, 0.05, "sparse", success_scale=10.0)
    paid = residual_transitions(episodes, base, 0.05, "sparse", success_scale=10.0, penalty=0.5)
    cost = 0.5 * np.mean(free.actions ** 2, axis=1)  # the stored actions are the clipped residuals
    ends = free.dones == 1.0
    np.testing.assert_allclose(paid.rewards[~ends], free.rewards[~ends] - cost[~ends], atol=1e-6)
    np.testing.assert_allclose(paid.rewards[ends], 10.0 * (1.0 - cost[ends]), atol=1e-5)  # as SuccessHold scales it


def test_the_sparse_reward_pays_one_at_success():
    env = SparseSuccess(SucceedsAtStep3())
    env.reset()
    assert [env.step(np.zeros(1))[1:3] for _ in range(3)] == [(0.0, False), (0.0, False), (1.0, True)]


def plan(vita_checkpoint, store, **sets) -> RLRun:
    overrides = {"reward": "sparse", "hold_success": "false", **{k: str(v) for k, v in sets.items()}}
    return plan_rl("PushT", "sac", "state", 1, overrides, vita_checkpoint,
                   demos_path=store if sets.get("demo_episodes") else None, say=lambda _: None)


def test_each_part_is_part_of_the_run_identity(vita_checkpoint, pusht_store_path):
    plain = plan(vita_checkpoint, pusht_store_path).spec.run_id
    ids = {plan(vita_checkpoint, pusht_store_path, **{key: value}).spec.run_id for key, value in [
        ("residual_scale", 0.05), ("exploration_ramp", 100), ("demo_episodes", 2), ("critic_warmup", 10)]}
    ids.add(plan(vita_checkpoint, pusht_store_path, exploration_ramp=100, exploration_unit="step").spec.run_id)
    ids.add(plan(vita_checkpoint, pusht_store_path, demo_episodes=2, demo_ratio=0.25).spec.run_id)
    ids.add(plan(vita_checkpoint, pusht_store_path, demo_episodes=1).spec.run_id)
    ids.add(plan(vita_checkpoint, pusht_store_path, residual_init="zero").spec.run_id)
    ids.add(plan(vita_checkpoint, pusht_store_path, residual_penalty=0.1).spec.run_id)
    ids.add(plan_rl("PushT", "sac", "state", 1, {}, vita_checkpoint).spec.run_id)  # dense env reward, held
    td3 = {"reward": "sparse", "hold_success": "false"}
    ids.add(plan_rl("PushT", "td3", "state", 1, td3, vita_checkpoint).spec.run_id)
    ids.add(plan_rl("PushT", "td3", "state", 1, {**td3, "actor_anchor": "0.4"}, vita_checkpoint).spec.run_id)
    assert len(ids | {plain}) == 13
    # at their defaults the new keys name no other run (runs named before them keep their ids)
    assert plan(vita_checkpoint, pusht_store_path, exploration_ramp=0, critic_warmup=0, demo_episodes=0,
                demo_ratio=0.5, residual_init="sb3", residual_penalty=0.0, actor_anchor=0.0).spec.run_id == plain


def test_a_repeated_or_resumed_run_with_the_same_seed_is_the_same_run(workdir, vita_checkpoint, pusht_store_path,
                                                                       capsys):
    flags = ["rl", "--algo", "sac", "--task", "PushT", "--seed", "1", "--residual-over", str(vita_checkpoint),
             *TINY, *RECIPE, "--demos-path", str(pusht_store_path), *QUICK]
    assert main([*flags, "--run-dir", "first"]) == 0
    assert main([*flags, "--run-dir", "again"]) == 0
    first, again = (Checkpoint.load(workdir / d / "last.pt") for d in ("first", "again"))
    assert first.run == again.run and first.step == again.step == 96
    assert all(torch.equal(first.model[k], again.model[k]) for k in first.model)
    assert "replay buffer seeded with" in capsys.readouterr().out
    assert main([*flags, "--run-dir", "first"]) == 0  # run again: found complete, not retrained
    assert "training it for" not in capsys.readouterr().out
    assert Checkpoint.load(workdir / "first" / "last.pt").model.keys() == first.model.keys()


@pytest.mark.parametrize("extra, message", [
    (["--set", "exploration_ramp=-5"], "exploration_ramp: expected a whole number of steps >= 0"),
    (["--set", "exploration_ramp=100", "--set", "exploration_unit=epoch"], "valid values: episode, step"),
    (["--set", "demo_episodes=two"], "demo_episodes: expected a whole number >= 0"),
    (["--set", "demo_ratio=1.5", "--set", "demo_episodes=1"], "demo_ratio: expected a number in (0, 1)"),
    (["--set", "critic_warmup=0.5"], "critic_warmup: expected a whole number >= 0"),
    (["--set", "residual_init=small"], "valid values: sb3, zero"),
    (["--set", "residual_penalty=-1"], "residual_penalty: expected a number >= 0"),
    (["--set", "actor_anchor=nan"], "actor_anchor: expected a number >= 0"),
    (["--set", "reward=sparse"], "needs hold_success false"),
    (["--set", "demo_episodes=99", "--set", "reward=sparse", "--set", "hold_success=false"], "holds only 3"),
    (["--set", "demo_episodes=1"], "records no rewards"),
    (["--set", "residual_scale=0", "--set", "demo_episodes=1", "--set", "reward=sparse",
      "--set", "hold_success=false"], "needs residual_scale > 0"),
])
def test_bad_recipe_values_are_one_line(workdir, capsys, vita_checkpoint, pusht_store_path, extra, message):
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over", str(vita_checkpoint),
                 "--demos-path", str(pusht_store_path), "--set", "n_timesteps=32", *extra, *QUICK]) == 2
    assert message in one_error_line(capsys)


def test_recipe_keys_need_a_residual_and_an_off_policy_algorithm(workdir, capsys, vita_checkpoint, pusht_store_path):
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--set", "exploration_ramp=10", *QUICK]) == 2
    assert "give --residual-over" in one_error_line(capsys)
    assert main(["rl", "--algo", "ppo", "--task", "PushT", "--residual-over", str(vita_checkpoint),
                 "--set", "critic_warmup=10", *QUICK]) == 2
    assert "valid: sac, td3 (got --algo ppo)" in one_error_line(capsys)
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over", str(vita_checkpoint),
                 "--set", "actor_anchor=0.4", *QUICK]) == 2
    assert "valid: td3 (got --algo sac)" in one_error_line(capsys)
    assert main(["rl", "--algo", "sac", "--task", "PushT", "--residual-over", str(vita_checkpoint),
                 "--demos-path", str(pusht_store_path), *QUICK]) == 2
    assert "give --set demo_episodes=N" in one_error_line(capsys)
