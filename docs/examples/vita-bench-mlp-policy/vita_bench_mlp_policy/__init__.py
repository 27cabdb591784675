"""A complete minimal vita-bench policy plugin: behaviour cloning with an MLP head.

The shared observation encoder comes from vita-bench; the head maps its features straight to the
normalized action chunk and is trained with an L1 loss.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch.nn.functional as F
from torch import nn

from vita_bench.policies import Policy, PolicyConfig, PolicySpec, check_positive
from vita_bench.policies.common.observers import make_observer


@dataclass
class MLPConfig(PolicyConfig):
    hidden_dim: int = 256
    """Width of the head's hidden layers."""
    layers: int = 2
    """Hidden layers of the head."""

    presets: ClassVar[dict[str, dict[str, Any]]] = {"cpu": {"hidden_dim": 128, "state_hidden_dim": 128}}

    def validate(self) -> None:  # runs at construction: a bad --set value stops before any work
        super().validate()
        check_positive(self, "hidden_dim", "layers")


class MLPPolicy(Policy):
    """MLP behaviour cloning (example plugin)."""

    name = "mlp_bc"
    config_class = MLPConfig

    def __init__(self, config: MLPConfig, spec: PolicySpec):
        super().__init__(config, spec)
        self.observer = make_observer(spec, config)  # the shared encoder: Policy.encode_observation calls it
        dims = [self.observer.out_dim] + [config.hidden_dim] * config.layers
        blocks = [m for a, b in zip(dims, dims[1:]) for m in (nn.Linear(a, b), nn.GELU())]
        self.head = nn.Sequential(*blocks, nn.Linear(dims[-1], spec.horizon * spec.action_dim))

    def predict_from_features(self, features):
        return self.head(features).view(-1, self.spec.horizon, self.spec.action_dim)

    def compute_loss(self, batch):
        pred = self.predict_chunk(batch)
        loss = F.l1_loss(pred, batch["action"])
        return loss, {"l1": float(loss.detach())}
