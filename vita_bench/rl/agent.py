"""The off-policy SB3 agent of a residual run: SAC, TD3 or DDPG with two additions.

- The exploration schedule (:mod:`vita_bench.rl.exploration`): while it ramps, the residual's
  sampled action is replaced by zero (the base acts alone) unless the schedule's draw lets it act;
  the replay buffer stores the zero, the residual that was executed.
- A critic warm-up: the first ``critic_warmup`` gradient steps train the critic only, so the actor
  moves off its initial output only once the critic has learned what the data is worth (the
  actor's and the entropy coefficient's optimizers skip their steps until then).
- An actor anchor (TD3 and DDPG): the actor maximizes ``Q / mean|Q| - actor_anchor * mean(r^2)``,
  TD3+BC's objective (arXiv 2106.06860, its alpha = 1 / ``actor_anchor``) with the frozen base as the
  behaviour policy, whose action is the residual ``r = 0``: a correction must raise the critic's
  value by more than it moves away from the base.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
from torch import nn

from vita_bench.rl.exploration import ExplorationSchedule
from vita_bench.rl.sb3.modeling import algorithm_class

OFF_POLICY = ("sac", "td3", "ddpg")
"""The algorithms a residual's schedule, demo buffer and critic warm-up apply to."""
ANCHORED = ("td3", "ddpg")
"""The algorithms whose actor loss is ``-critic.q1_forward(s, actor(s))``, which the anchor reshapes."""
INITS = ("sb3", "zero")
"""``residual_init``: SB3's initialization, or the actor's last layer zeroed."""


def zero_final_layer(model, algo: str) -> None:
    """Zero the layer that outputs the action (mean), so that the deterministic residual starts at
    exactly 0, the base's own actions: SB3's random initialization is a fixed correction of its own,
    a few percent of the bound at real states, which already costs a precise task its successes.
    Exploration noise (SAC's log std, PPO's) is left as it is."""
    head = model.policy.action_net if algo not in OFF_POLICY else model.actor.mu
    final = [m for m in head.modules() if isinstance(m, nn.Linear)][-1]
    nn.init.zeros_(final.weight)
    nn.init.zeros_(final.bias)
    if getattr(model, "actor_target", None) is not None:  # TD3 and DDPG start their target from the actor
        model.actor_target.load_state_dict(model.actor.state_dict())


@contextmanager
def actor_frozen(model):
    """Inside, the actor's (and SAC's entropy coefficient's) optimizer steps do nothing."""
    optimizers = [model.actor.optimizer] + [o for o in [getattr(model, "ent_coef_optimizer", None)] if o is not None]
    for optimizer in optimizers:
        optimizer.step = lambda *args, **kwargs: None  # shadows the class's step for this object
    try:
        yield
    finally:
        for optimizer in optimizers:
            del optimizer.step


def anchor_actor(model, weight: float) -> None:
    """Make the actor's objective TD3+BC's with the base as the behaviour (see the module's text).

    TD3 and DDPG call ``critic.q1_forward`` only for the actor's loss (the critic's own loss and its
    target use ``critic(...)``), so shadowing it on this critic object changes that loss alone."""
    q1_forward = type(model.critic).q1_forward.__get__(model.critic)

    def anchored(observations, actions):
        q = q1_forward(observations, actions)
        return q / q.abs().mean().detach().clamp_min(1e-6) - weight * actions.pow(2).mean(dim=1, keepdim=True)

    model.critic.q1_forward = anchored


class ResidualAgent:
    """Mixed into an SB3 off-policy algorithm by :func:`residual_agent_class`."""

    exploration: ExplorationSchedule = ExplorationSchedule()
    critic_warmup: int = 0

    def configure_residual(self, exploration: ExplorationSchedule, critic_warmup: int, seed: int,
                           actor_anchor: float = 0.0) -> None:
        self.exploration, self.critic_warmup = exploration, int(critic_warmup)
        if actor_anchor:
            anchor_actor(self, actor_anchor)
        self._gate_rng = np.random.default_rng(seed)  # its own stream: SB3's generators draw as without it
        self._gates: np.ndarray | None = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "exploration", "critic_warmup", "_gate_rng", "_gates"]

    def _sample_action(self, learning_starts, action_noise=None, n_envs=1):
        action, buffer_action = super()._sample_action(learning_starts, action_noise, n_envs)
        if not self.exploration.active:
            return action, buffer_action
        if self._gates is None or self.exploration.unit == "step":
            self._gates = self.exploration.draw(self.num_timesteps, n_envs, self._gate_rng)
        acts = self._gates[:, None]
        return np.where(acts, action, 0.0).astype(action.dtype), np.where(acts, buffer_action, 0.0).astype(
            buffer_action.dtype)

    def _store_transition(self, replay_buffer, buffer_action, new_obs, reward, dones, infos) -> None:
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)
        if self.exploration.active and self.exploration.unit == "episode" and self._gates is not None:
            for i in np.flatnonzero(dones):  # a new episode: a new draw
                self._gates[i] = self.exploration.draw(self.num_timesteps, 1, self._gate_rng)[0]

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        frozen = min(gradient_steps, max(0, self.critic_warmup - self._n_updates))
        if frozen:
            with actor_frozen(self):
                super().train(frozen, batch_size)
        if gradient_steps > frozen:
            super().train(gradient_steps - frozen, batch_size)


def residual_agent_class(algo: str):
    """SB3's ``algo`` class with :class:`ResidualAgent` mixed in."""
    cls = algorithm_class(algo)
    return type(f"Residual{cls.__name__}", (ResidualAgent, cls), {})
