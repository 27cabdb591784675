"""VITA's configuration; defaults are the paper's (Table of VITA hyperparameters)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.policies.config import (
    CPU_IMAGE_RECIPE,
    PolicyConfig,
    check_nonnegative,
    check_positive,
    with_trunk_presets,
)

VARIANTS = ("mlp", "grid")


@dataclass
class VITAConfig(PolicyConfig):
    variant: str = "mlp"
    """``"mlp"``: vector features and the MLP flow net (the paper's main VITA); ``"grid"``: the
    9x512 grid tokens plus a state token (10 x 512) as the flow source, a transformer flow net
    with AdaLN time modulation (no cross-attention) and a latent action of the same token shape."""
    latent_dim: int = 512
    """Shared by the vision head, the action autoencoder and the flow net."""
    flow_layers: int = 4
    """Blocks of the velocity net (MLP blocks, or transformer blocks in the grid variant)."""
    flow_mlp_ratio: float = 4.0
    """Hidden width of each flow block's MLP, as a multiple of ``latent_dim``."""
    time_sinusoid_dim: int = 256
    """Sinusoid width of the flow-time embedding."""
    flow_heads: int = 8
    """Attention heads of the grid variant's transformer flow net (RoPE and QK-norm inside)."""
    flow_dropout: float = 0.0
    """Attention dropout of the grid variant's flow net."""
    encoder_layers: int = 4
    """Strided Conv1d layers of the action encoder; the horizon must divide by 2**encoder_layers."""
    decoder_blocks: int = 4
    """MLP blocks of the action decoder (MLP variant)."""
    euler_steps: int = 6
    """Euler steps of the flow solver, at inference and in the FLC / FLD training terms."""
    ot_pairing: bool = True
    """Exact minibatch OT re-pairing (OT-CFM); off gives independent CFM."""
    sigma: float = 0.0
    """Gaussian noise added to the straight path x_t (0: none, the paper's)."""
    fm_weight: float = 1.0
    """Weight of the flow-matching loss (velocity MSE)."""
    ae_weight: float = 0.5
    """Weight of the action autoencoder's L1 reconstruction."""
    fld_weight: float = 0.5
    """Weight of FLD: L1 between the decoded solved latent and the actions."""
    flc_weight: float = 1.0
    """Weight of FLC: MSE between the solved latent and z1."""
    enc_contrastive_weight: float = 1e-4
    """InfoNCE(z0, z1); the paper's 1e-4 (the reference code's main branch uses 0)."""
    flow_contrastive_weight: float = 0.0
    """InfoNCE(z0, solved latent) weight."""
    contrastive_temperature: float = 0.07
    """Temperature of the InfoNCE terms."""
    variational: bool = False
    """Action VAE ablation: the encoder predicts (mu, log var); KL weighted by ``kl_weight``."""
    kl_weight: float = 1e-6
    """Weight of the KL term (``variational`` only)."""

    variants: ClassVar[tuple[str, ...]] = VARIANTS
    presets: ClassVar[dict[str, dict[str, Any]]] = with_trunk_presets({
        # The main job's sizes; its budget (steps, batch, demos) is the task's CPU state recipe.
        "cpu": {
            **CPU_IMAGE_RECIPE,
            "latent_dim": 128,
            "flow_layers": 2,
            "decoder_blocks": 1,
            "state_hidden_dim": 128,
            "warmup_steps": 200,
            "lr": 1e-3,
        },
    })

    def validate(self) -> None:
        super().validate()
        check_positive(self, "latent_dim", "flow_layers", "flow_mlp_ratio", "time_sinusoid_dim", "flow_heads",
                       "encoder_layers", "decoder_blocks", "euler_steps", "contrastive_temperature")
        check_nonnegative(self, "flow_dropout", "sigma", "fm_weight", "ae_weight", "fld_weight", "flc_weight",
                          "enc_contrastive_weight", "flow_contrastive_weight", "kl_weight")
