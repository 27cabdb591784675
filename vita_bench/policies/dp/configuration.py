"""DP's configuration; defaults are the paper's (Table "Diffusion policy hyperparameters")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.errors import UsageError
from vita_bench.policies.config import (
    CPU_IMAGE_RECIPE,
    PolicyConfig,
    check_choice,
    check_nonnegative,
    check_positive,
    with_trunk_presets,
)


@dataclass
class DPConfig(PolicyConfig):
    # optimization (paper: Adam 1e-4, backbone scale 0.1, betas (0.95, 0.999), wd 1e-6, cosine, 500 warm-up)
    optimizer: str = "adam"
    backbone_lr_scale: float = 0.1
    grad_clip_norm: float = 10.0
    """LeRobot's default for DP (the paper does not state one)."""
    # U-Net (the paper: (512, 1024, 2048) or (256, 512, 1024); its 81.82 M implies the latter)
    down_dims: tuple[int, ...] = (256, 512, 1024)
    """Channels per U-Net level; the horizon must divide by 2**(levels - 1)."""
    kernel_size: int = 5
    """Conv1d kernel size of the U-Net."""
    n_groups: int = 8
    """GroupNorm groups of the U-Net."""
    step_embed_dim: int = 128
    """Width of the diffusion-step embedding."""
    # DDPM
    num_train_timesteps: int = 100
    """DDPM steps of the training noise schedule."""
    beta_schedule: str = "squaredcos_cap_v2"
    """``linear``, ``scaled_linear`` or ``squaredcos_cap_v2`` (diffusers' DDPMScheduler)."""
    beta_start: float = 1e-4
    beta_end: float = 2e-2
    """Listed by the paper; ignored by the squaredcos_cap_v2 schedule."""
    prediction_type: str = "epsilon"
    """What the U-Net predicts: the noise (``epsilon``) or the clean chunk (``sample``)."""
    clip_sample: bool = True
    """Clip each denoised estimate to ``[-clip_sample_range, clip_sample_range]``."""
    clip_sample_range: float = 1.0
    num_inference_steps: int = 10
    """Denoising steps at inference (at most ``num_train_timesteps``)."""
    mask_loss_for_padding: bool = False
    """Leave the padded steps past an episode's end out of the loss."""

    presets: ClassVar[dict[str, dict[str, Any]]] = with_trunk_presets({
        "cpu": {
            **CPU_IMAGE_RECIPE,
            "backbone_lr_scale": 1.0,  # the CPU recipe's conv trunk learns from scratch
            "down_dims": (64, 128, 256),
            "step_embed_dim": 64,
            "state_hidden_dim": 256,
            "warmup_steps": 200,
            "lr": 3e-4,
        },
    })

    def validate(self) -> None:
        super().validate()
        check_choice(self, "prediction_type", ("epsilon", "sample"))
        check_choice(self, "beta_schedule", ("linear", "scaled_linear", "squaredcos_cap_v2"))
        check_positive(self, "down_dims", "kernel_size", "n_groups", "step_embed_dim", "num_train_timesteps",
                       "num_inference_steps", "clip_sample_range")
        check_nonnegative(self, "beta_start", "beta_end")
        if self.num_inference_steps > self.num_train_timesteps:
            raise UsageError(f"num_inference_steps ({self.num_inference_steps}) cannot exceed "
                             f"num_train_timesteps ({self.num_train_timesteps})")
