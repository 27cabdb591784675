"""ACT's configuration; defaults are the paper's ACT table (LeRobot's ACT otherwise)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.policies.config import (
    CPU_IMAGE_RECIPE,
    PolicyConfig,
    check_choice,
    check_nonnegative,
    check_positive,
    with_trunk_presets,
)


@dataclass
class ACTConfig(PolicyConfig):
    # optimization (paper: Adam, lr 1e-5, betas (0.9, 0.999), wd 1e-4, backbone x0.1, cosine, 2000 warm-up)
    optimizer: str = "adam"
    lr: float = 1e-5
    backbone_lr_scale: float = 0.1
    betas: tuple[float, float] = (0.9, 0.999)
    weight_decay: float = 1e-4
    warmup_steps: int = 2000
    grad_clip_norm: float = 10.0
    ema: bool = False
    """LeRobot's ACT keeps no EMA weights."""
    # transformer
    dim_model: int = 512
    """Token width of the transformer."""
    n_heads: int = 8
    """Attention heads."""
    dim_feedforward: int = 3200
    """Hidden width of each transformer layer's feed-forward block."""
    activation: str = "relu"
    """Feed-forward activation: ``relu``, ``gelu`` or ``glu``."""
    pre_norm: bool = False
    """LayerNorm before (true) or after (false) each sublayer."""
    n_encoder_layers: int = 4
    """Layers of the transformer encoder over the observation tokens."""
    n_decoder_layers: int = 1
    """Layers of the action decoder (LeRobot's 1)."""
    dropout: float = 0.1
    """Dropout in the transformer layers."""
    # CVAE
    use_vae: bool = True
    """Train with the CVAE's action encoder (the latent is zero at inference)."""
    latent_dim: int = 32
    """Width of the CVAE latent."""
    n_vae_encoder_layers: int = 4
    """Layers of the CVAE's action encoder."""
    kl_weight: float = 10.0
    """Weight of the KL term."""

    presets: ClassVar[dict[str, dict[str, Any]]] = with_trunk_presets({
        "cpu": {
            **CPU_IMAGE_RECIPE,
            "backbone_lr_scale": 1.0,  # the CPU recipe's conv trunk learns from scratch
            "dim_model": 128,
            "n_heads": 4,
            "dim_feedforward": 512,
            "n_encoder_layers": 2,
            "n_vae_encoder_layers": 2,
            "state_hidden_dim": 256,
            "warmup_steps": 200,
            "lr": 1e-4,
        },
    })

    def validate(self) -> None:
        super().validate()
        check_choice(self, "activation", ("relu", "gelu", "glu"))
        check_positive(self, "dim_model", "n_heads", "dim_feedforward", "n_encoder_layers", "n_decoder_layers",
                       "latent_dim", "n_vae_encoder_layers")
        check_nonnegative(self, "dropout", "kl_weight")
