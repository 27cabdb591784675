"""DP: Diffusion Policy (Chi et al. 2023) with the 1-D U-Net + FiLM, as the paper ran it.

The observation features (the shared observer's [state | pooled ResNet] vector, which the paper's
parameter count implies) and the step embedding form FiLM's global condition. Training: DDPM
with 100 steps and the squared-cosine schedule, epsilon prediction, MSE. Sampling: 10 DDPM steps
(timesteps 90, 80, ..., 0) with the predicted x0 clipped to [-1, 1], so states and actions are
min-max normalized to [-1, 1]. The noise schedule and the sampler's update are diffusers'
``DDPMScheduler``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler

from vita_bench.errors import UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.common.cache import WeightCache
from vita_bench.policies.common.observers import make_observer
from vita_bench.policies.common.unet import ConditionalUnet1d
from vita_bench.policies.dp.configuration import DPConfig


class DPPolicy(Policy):
    name = "dp"
    config_class = DPConfig
    normalization = "min_max"

    def __init__(self, config: DPConfig, spec: PolicySpec):
        super().__init__(config, spec)
        factor = 2 ** (len(config.down_dims) - 1)
        if spec.horizon % factor:
            raise UsageError(f"DP's U-Net with {len(config.down_dims)} levels needs a horizon divisible by "
                             f"{factor}, got {spec.horizon}")
        self.observer = make_observer(spec, config)
        self.unet = ConditionalUnet1d(spec.action_dim, self.observer.out_dim, config.step_embed_dim,
                                      tuple(config.down_dims), config.kernel_size, config.n_groups)
        self.scheduler = DDPMScheduler(
            num_train_timesteps=config.num_train_timesteps, beta_schedule=config.beta_schedule,
            beta_start=config.beta_start, beta_end=config.beta_end, prediction_type=config.prediction_type,
            clip_sample=config.clip_sample, clip_sample_range=config.clip_sample_range,
        )
        self.scheduler.set_timesteps(config.num_inference_steps)
        self._step_cache = WeightCache()

    def conditioning_modules(self):
        return self.unet.film_modules()

    def _step_embeddings(self, device, dtype) -> torch.Tensor:
        steps = self.scheduler.timesteps
        return self._step_cache.get([self.unet.step_encoder], device, dtype,
                                    lambda: self.unet.step_encoder(steps.to(device)).to(dtype))

    def predict_from_features(self, features):
        B = features.shape[0]
        timesteps = self.scheduler.timesteps.tolist()
        K = len(timesteps)
        step_emb = self._step_embeddings(features.device, features.dtype)  # (K, E)
        # Every block's FiLM output for every step in one batched call per block.
        films = self.unet.films(step_emb.repeat_interleave(B, dim=0), features.repeat(K, 1))
        films = [f.view(K, B, -1) for f in films]
        x = noise.randn(B, self.spec.horizon, self.spec.action_dim, device=features.device, dtype=features.dtype)
        generators = noise.row_generators(B)  # DDPM step noise per row (diffusers takes a list)
        for k, t in enumerate(timesteps):
            out = self.unet.denoise(x, [f[k] for f in films])
            x = self.scheduler.step(out, t, x, generator=generators).prev_sample
        return x

    def compute_loss(self, batch):
        actions = batch["action"]
        features = self.encode_observation(batch)
        eps = torch.randn_like(actions)
        steps = torch.randint(0, self.config.num_train_timesteps, (len(actions),), device=actions.device)
        noisy = self.scheduler.add_noise(actions, eps, steps)
        pred = self.unet(noisy, steps, features)
        target = eps if self.config.prediction_type == "epsilon" else actions
        loss = F.mse_loss(pred, target, reduction="none")
        if self.config.mask_loss_for_padding and "action_is_pad" in batch:
            loss = loss * (~batch["action_is_pad"]).unsqueeze(-1)
        loss = loss.mean()
        return loss, {"diffusion": float(loss.detach())}
