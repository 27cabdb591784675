"""The ``sb3`` policy: a Stable-Baselines3 actor run by vita-bench's shared code.

It holds the acting part of an SB3 policy network (features extractor, latent net, action net) and
acts one step at a time (``horizon = n_action_steps = 1``). SB3 acts in [-1, 1] on observations it
normalized with VecNormalize; the runner's ``min_max`` normalizer reproduces both: state statistics
are VecNormalize's mean and standard deviation (identity without it) and action bounds are the
task's (see :mod:`vita_bench.rl.sb3.importing`). Actions are the deterministic ones (the
Gaussian mean; SAC's squashed mean), as SB3's ``predict(deterministic=True)`` gives.
"""

from __future__ import annotations

import json

import numpy as np
import torch
from gymnasium import spaces
from torch import nn

from vita_bench.envs import get_task
from vita_bench.errors import UsageError
from vita_bench.policies import episode_memory, noise
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.rl.sb3.configuration import SB3Config
from vita_bench.rl.sb3.residual import ResidualBase
from vita_bench.wrappers import image_keys

ACTIVATION_MODULES = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU, "leaky_relu": nn.LeakyReLU,
                      "gelu": nn.GELU, "silu": nn.SiLU}


def algorithm_class(algo: str):
    """SB3's algorithm class by vita-bench's name for it."""
    import stable_baselines3

    return getattr(stable_baselines3, algo.upper())


def observation_space(spec: PolicySpec, residual: bool = False) -> spaces.Space:
    """The space an SB3 model sees through :func:`vita_bench.wrappers.make_sb3_env` (images channel-first,
    as SB3 transposes them); a residual also sees the base action (:mod:`vita_bench.rl.sb3.residual`)."""
    state = spaces.Box(-np.inf, np.inf, (spec.state_dim + (spec.action_dim if residual else 0),), np.float32)
    if spec.obs_mode == "state":
        return state
    state_key, image_key = image_keys(get_task(spec.task).camera)
    return spaces.Dict({state_key: state, image_key: spaces.Box(0, 255, spec.image_shape, np.uint8)})


def build_sb3_policy(config: SB3Config, spec: PolicySpec):
    """A fresh SB3 policy of the config's architecture for the task's spaces."""
    kwargs = {}
    if config.net_arch:
        kwargs["net_arch"] = json.loads(config.net_arch)
    if config.activation:
        kwargs["activation_fn"] = ACTIVATION_MODULES[config.activation]
    alias = "MlpPolicy" if spec.obs_mode == "state" else "MultiInputPolicy"
    policy_class = algorithm_class(config.algo).policy_aliases[alias]
    actions = spaces.Box(-1.0, 1.0, (spec.action_dim,), np.float32)
    try:
        return policy_class(observation_space(spec, config.residual), actions, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, KeyError) as exc:
        raise UsageError(f"SB3 {config.algo} policy cannot be built with net_arch={config.net_arch!r}, "
                         f"activation={config.activation!r} ({type(exc).__name__}: {exc})") from exc


def acting_parts(sb3_policy, algo: str) -> dict[str, nn.Module]:
    """The modules of an SB3 policy that compute its deterministic action."""
    if algo in ("ppo", "a2c"):
        return {"features_extractor": sb3_policy.pi_features_extractor,
                "latent": sb3_policy.mlp_extractor.policy_net, "action_net": sb3_policy.action_net}
    actor = sb3_policy.actor
    if algo == "sac":
        return {"features_extractor": actor.features_extractor, "latent": actor.latent_pi, "action_net": actor.mu}
    return {"features_extractor": actor.features_extractor, "latent": nn.Identity(), "action_net": actor.mu}


class SB3Policy(Policy):
    """A Stable-Baselines3 model (PPO, A2C, SAC, TD3, DDPG), imported from its file; one action per step.

    Residual mode (``config.base`` set, ``vita-bench rl --residual-over``): the actor corrects a frozen
    chunk policy held as ``self.base`` (:class:`~vita_bench.rl.sb3.residual.ResidualBase`), whose
    action queue lives in each evaluation episode's memory; observations and actions are then raw
    (identity statistics) and the base normalizes for itself.
    """

    name = "sb3"
    config_class = SB3Config
    learns_from_demos = False
    trained_by = "vita-bench rl"
    checkpoint_importer = "vita_bench.rl.sb3.importing:import_checkpoint"
    normalization = "min_max"
    horizon = 1
    n_action_steps = 1

    def __init__(self, config: SB3Config, spec: PolicySpec):
        super().__init__(config, spec)
        if spec.horizon != 1 or spec.n_action_steps != 1:
            raise UsageError(f"an SB3 policy acts one step at a time; got horizon {spec.horizon}")
        sb3_policy = build_sb3_policy(config, spec)
        self.sb3_observation_space = sb3_policy.observation_space
        self.normalize_images = sb3_policy.normalize_images
        parts = acting_parts(sb3_policy, config.algo)
        self.features_extractor = parts["features_extractor"]
        self.latent = parts["latent"]
        self.action_net = parts["action_net"]
        if spec.obs_mode == "image":
            self.state_key, self.image_key = image_keys(get_task(spec.task).camera)
        self.base = None
        if config.residual:
            if spec.obs_mode != "state":
                raise UsageError("a residual SB3 policy acts on state observations; use obs_mode state")
            self.base = ResidualBase.from_description(config.base)
            if self.base.action_dim != spec.action_dim:
                raise UsageError(f"the residual's base acts in {self.base.action_dim} dimensions, task "
                                 f"{spec.task!r} in {spec.action_dim}")

    def copy_from(self, sb3_policy) -> None:
        """Take the weights of a trained SB3 policy of this architecture."""
        for name, module in acting_parts(sb3_policy, self.config.algo).items():
            getattr(self, name).load_state_dict(module.state_dict())

    def encoder_modules(self) -> list[nn.Module]:
        return [self.features_extractor]

    def encode_observation(self, obs):
        from stable_baselines3.common.preprocessing import preprocess_obs

        state = obs["state"]
        if self.base is not None:
            memories, streams = episode_memory.row_memories(len(state)), noise.row_generators(len(state))
            base_action = self.base.next_actions(state, memories, streams)
            return self.features_extractor(self.base.residual_input(state, base_action)), base_action
        if self.config.clip_obs is not None:
            state = state.clamp(-self.config.clip_obs, self.config.clip_obs)
        if self.spec.obs_mode == "state":
            sb3_obs = state
        else:  # SB3 takes images as uint8 values and scales them itself
            sb3_obs = {self.state_key: state, self.image_key: obs["image"] * 255.0}
        return self.features_extractor(preprocess_obs(sb3_obs, self.sb3_observation_space, self.normalize_images))

    def predict_from_features(self, features):
        if self.base is not None:
            features, base_action = features
        action = self.action_net(self.latent(features))
        if self.config.algo == "sac":
            action = torch.tanh(action)
        elif self.config.on_policy:  # a Gaussian's mean, clipped to the bounds as SB3's predict does
            action = action.clamp(-1.0, 1.0)
        if self.base is not None:
            action = self.base.apply(base_action, action, self.config.residual_scale)
        return action.unsqueeze(1)

    def compute_loss(self, batch):
        raise UsageError("the sb3 policy is not trained on demos: train it with `vita-bench rl` (or SB3 itself) "
                         "and evaluate the model file with `vita-bench eval --policy sb3 --checkpoint FILE`")
