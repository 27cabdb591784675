"""DP's configuration; defaults are the paper's (Table "Diffusion policy hyperparameters")."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.errors import UsageError
from vita_bench.policies.config import PolicyConfig, check_choice, check_nonnegative, check_positive


@dataclass
class DPConfig(PolicyConfig):
    # optimization (paper: Adam 1e-4, backbone scale 0.1, betas (0.95, 0.999), wd 1e-6, cosine, 500 warm-up)
    optimizer: str = "adam"
    backbone_lr_scale: float = 0.1
    grad_clip_norm: float = 10.0
    """LeRobot's default for DP (the paper does not state one)."""
    # U-Net (the paper: (512, 1024, 2048) or (256, 512, 1024); its 81.82 M implies the latter)
    down_dims: tuple[int, ...] = (256, 512, 1024)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 128
    # DDPM
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    beta_start: float = 1e-4
    beta_end: float = 2e-2
    """Listed by the paper; ignored by the squaredcos_cap_v2 schedule."""
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    clip_sample_range: float = 1.0
    num_inference_steps: int = 10
    mask_loss_for_padding: bool = False

    presets: ClassVar[dict[str, dict[str, Any]]] = {
        "cpu": {
            "down_dims": (64, 128, 256),
            "step_embed_dim": 64,
            "state_hidden_dim": 256,
            "warmup_steps": 200,
            "lr": 3e-4,
        },
    }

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
