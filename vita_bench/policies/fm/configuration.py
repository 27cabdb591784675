"""FM's configuration; defaults are the paper's (Table "Flow Matching (FM) Policy hyperparameters")."""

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

VARIANTS = ("transformer", "mlp", "unet", "cross")


@dataclass
class FMConfig(PolicyConfig):
    variant: str = "transformer"
    """``"transformer"``: transformer + AdaLN on vector features (the paper's FM);
    ``"mlp"``: per-timestep MLP blocks + AdaLN (no attention); ``"unet"``: 1-D U-Net + FiLM;
    ``"cross"``: transformer + cross-attention over the 9x512 grid tokens (plus a state token)."""
    hidden_dim: int = 512
    """Width of the velocity net (token width, or the MLP blocks' width)."""
    num_layers: int = 4
    """Blocks of the velocity net (transformer, mlp and cross variants)."""
    num_heads: int = 8
    """Attention heads (transformer and cross variants)."""
    mlp_ratio: float = 4.0
    """Hidden width of each block's MLP, as a multiple of ``hidden_dim``."""
    dropout: float = 0.1
    """Dropout inside the velocity net's blocks."""
    qk_norm: bool = True
    """LayerNorm on attention queries and keys."""
    rope: bool = True
    """Rotary position embedding over the action steps."""
    time_sinusoid_dim: int = 256
    """Sinusoid width of the flow-time embedding (t in [0, 1], unscaled); its MLP is 4x wide."""
    euler_steps: int = 6
    """Euler steps from noise to the action chunk at inference."""
    sigma_min: float = 0.0
    """The "Target" conditional flow matcher (Lipman et al.): x_t = t x1 + (1 - (1 - s) t) eps."""
    # U-Net variant
    unet_down_dims: tuple[int, ...] = (256, 512, 1024)
    """Channels per U-Net level (unet variant); the horizon must divide by 2**(levels - 1)."""
    unet_step_embed_dim: int = 256
    """Width of the U-Net's flow-time embedding."""
    unet_kernel_size: int = 5
    """Conv1d kernel size of the U-Net."""
    unet_groups: int = 8
    """GroupNorm groups of the U-Net."""

    variants: ClassVar[tuple[str, ...]] = VARIANTS
    presets: ClassVar[dict[str, dict[str, Any]]] = with_trunk_presets({
        "cpu": {
            **CPU_IMAGE_RECIPE,
            "hidden_dim": 128,
            "num_layers": 2,
            "num_heads": 4,
            "time_sinusoid_dim": 64,
            "unet_down_dims": (64, 128, 256),
            "unet_step_embed_dim": 64,
            "state_hidden_dim": 256,
            "warmup_steps": 200,
            "lr": 3e-4,
        },
    })

    def validate(self) -> None:
        super().validate()
        check_positive(self, "hidden_dim", "num_layers", "num_heads", "mlp_ratio", "time_sinusoid_dim", "euler_steps",
                       "unet_down_dims", "unet_step_embed_dim", "unet_kernel_size", "unet_groups")
        check_nonnegative(self, "dropout", "sigma_min")
