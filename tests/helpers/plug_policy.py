"""A plugin-style policy (an MLP from the state to the chunk) for the bench's tests."""

from __future__ import annotations

import dataclasses

from torch import nn

from vita_bench.policies import Policy, PolicyConfig


class PlugConfig(PolicyConfig):
    pass


class Plug(Policy):
    """A plugin-style policy: an MLP from the state to the chunk."""

    name = "plug"
    config_class = dataclasses.dataclass(PlugConfig)

    def __init__(self, config, spec):
        super().__init__(config, spec)
        self.net = nn.Sequential(nn.Linear(spec.state_dim, 64), nn.ReLU(), nn.Linear(64, spec.horizon * spec.action_dim))

    def encode_observation(self, obs):
        return obs["state"]

    def predict_from_features(self, features):
        return self.net(features).view(-1, self.spec.horizon, self.spec.action_dim)

    def compute_loss(self, batch):
        loss = (self.predict_chunk(batch).float() - batch["action"]).pow(2).mean()
        return loss, {}
