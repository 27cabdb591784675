"""A replay buffer seeded with the task's demonstrations (RLPD, arXiv 2302.02948), for a residual.

The scripted demos are successful episodes, so they show the critic what success is worth long
before the residual finds it. A demo step becomes a residual transition: the base is run over the
demo's states as it runs in an episode (its chunk queue, one noise stream per demo), the residual
observation is what :class:`~vita_bench.rl.residual.ResidualEnv` would show, and the residual
action is the correction that turns the base's action into the demo's, ``(demo - base) / (scale *
half_range)``, clipped to the residual's bound [-1, 1] (the demo and the base often differ by more
than the bound allows; :attr:`DemoTransitions.within_bound` says how often). The last step of each
demo is its success (every task ends its episode there): it is terminal and pays the success reward.

:class:`DemoSeededReplayBuffer` is SB3's ``ReplayBuffer`` for the online data, with the demo
transitions beside it; every sampled batch takes ``demo_ratio`` of its rows from the demos.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from vita_bench.datasets.observation import state_keys
from vita_bench.errors import UsageError
from vita_bench.policies.noise import episode_generator
from vita_bench.rl.residual import residual_cost

DEMO_REWARDS = ("env", "sparse")
"""The rewards a demo transition can pay: the store records the task's own reward (``env``), and
``sparse`` is 1 at its last (success) step."""


@dataclass(frozen=True)
class DemoTransitions:
    """Demo steps as residual transitions, one row each."""

    observations: np.ndarray
    actions: np.ndarray
    """Residuals in [-1, 1]."""
    next_observations: np.ndarray
    rewards: np.ndarray
    dones: np.ndarray
    within_bound: float
    """The fraction of action components whose correction needed no clipping."""

    def __len__(self) -> int:
        return len(self.actions)


def check_demo_seeding(scale: float, reward: str, records_rewards: bool, store: str = "the demo store") -> None:
    """What seeding a residual's buffer with demos needs, refused in one line: a residual that can
    express a correction, and a reward the demos record (``env`` needs the store's rewards)."""
    if scale <= 0:
        raise UsageError("demo_episodes needs residual_scale > 0: a zero residual cannot express a demo")
    if reward not in DEMO_REWARDS:
        raise UsageError(f"demo_episodes needs a reward the demos record; valid: {', '.join(DEMO_REWARDS)} "
                         f"(got {reward})")
    if reward == "env" and not records_rewards:
        raise UsageError(f"{store} records no rewards (an older store); seed the buffer with reward sparse "
                         "(--set reward=sparse --set hold_success=false), or remake the store with `vita-bench demos`")


def demo_rewards(episode: dict[str, np.ndarray], reward: str, success_scale: float,
                 cost: np.ndarray | float = 0.0) -> np.ndarray:
    """A successful demo's rewards under ``reward`` (checked by :func:`check_demo_seeding`), less each
    step's ``cost``; the last (success) step's is multiplied by ``success_scale`` (``1 / (1 - gamma)``
    under ``hold_success``, else 1)."""
    if reward == "sparse":
        rewards = np.zeros(len(episode["action"]), np.float32)
        rewards[-1] = 1.0
    else:
        rewards = np.asarray(episode["reward"], np.float32).copy()
    rewards = (rewards - cost).astype(np.float32)
    rewards[-1] *= success_scale
    return rewards


def residual_transitions(episodes: list[dict[str, np.ndarray]], base, scale: float, reward: str,
                         success_scale: float = 1.0, penalty: float = 0.0) -> DemoTransitions:
    """The demo ``episodes`` (store episodes) as transitions of a residual with ``scale`` over ``base``
    (:class:`~vita_bench.rl.sb3.residual.ResidualBase`), their rewards less the residual's cost as
    :class:`~vita_bench.rl.residual.ResidualEnv` charges it online (before the success step's scale)."""
    check_demo_seeding(scale, reward, all("reward" in episode for episode in episodes))
    _, half = base._half_range()
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("obs", "act", "next", "rew", "done")}
    inside = total = 0
    for k, episode in enumerate(episodes):
        states = torch.as_tensor(np.concatenate([episode[key] for key in state_keys("state")], axis=1),
                                 dtype=torch.float32)
        memory, generator = {}, episode_generator(k)
        base_actions = torch.cat([base.next_actions(states[t:t + 1], [memory], [generator])
                                  for t in range(len(states))])
        obs = base.residual_input(states, base_actions).numpy()
        raw = ((torch.as_tensor(episode["action"], dtype=torch.float32) - base_actions) / (scale * half)).numpy()
        inside += int((np.abs(raw) <= 1.0).sum())
        total += raw.size
        parts["obs"].append(obs)
        parts["act"].append(np.clip(raw, -1.0, 1.0))
        parts["next"].append(np.concatenate([obs[1:], obs[-1:]]))  # the last is terminal: its next is unused
        parts["rew"].append(demo_rewards(episode, reward, success_scale, residual_cost(raw, penalty)))
        done = np.zeros(len(obs), np.float32)
        done[-1] = 1.0
        parts["done"].append(done)
    cat = {k: np.concatenate(v).astype(np.float32) for k, v in parts.items()}
    return DemoTransitions(cat["obs"], cat["act"], cat["next"], cat["rew"], cat["done"], inside / max(1, total))


class DemoSeededReplayBuffer(ReplayBuffer):
    """SB3's replay buffer (the online transitions) with fixed demo transitions sampled beside them."""

    def __init__(self, *args, demos: DemoTransitions, demo_ratio: float = 0.5, **kwargs):
        super().__init__(*args, **kwargs)
        if not 0.0 < demo_ratio < 1.0:
            raise UsageError(f"bad value {demo_ratio!r} for demo_ratio: expected a number in (0, 1)")
        if demos.observations.shape[1:] != self.obs_shape or demos.actions.shape[1:] != (self.action_dim,):
            raise UsageError(f"demo transitions of shape {demos.observations.shape[1:]} and {demos.actions.shape[1:]} "
                             f"do not fit this buffer's {self.obs_shape} and ({self.action_dim},)")
        self.demos, self.demo_ratio = demos, float(demo_ratio)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        n_demo = int(round(batch_size * self.demo_ratio))
        online = super().sample(batch_size - n_demo, env=env)
        rows = np.random.randint(0, len(self.demos), size=n_demo)  # SB3's own (seeded) generator, as super()
        d = self.demos
        demo = (d.observations[rows], d.actions[rows], d.next_observations[rows], d.dones[rows, None],
                d.rewards[rows, None])
        return ReplayBufferSamples(*(torch.cat([mine, self.to_torch(theirs)]) for mine, theirs in zip(online[:5], demo)))
