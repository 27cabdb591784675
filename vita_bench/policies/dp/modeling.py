"""DP: Diffusion Policy (Chi et al. 2023) with the 1-D U-Net + FiLM, as the paper ran it.

The observation features (the shared observer's [state | pooled ResNet] vector, which the paper's
parameter count implies) and the step embedding form FiLM's global condition. Training: DDPM
with 100 steps and the squared-cosine schedule, epsilon prediction, MSE. Sampling: 10 DDPM steps
(timesteps 90, 80, ..., 0) with the predicted x0 clipped to [-1, 1], so states and actions are
min-max normalized to [-1, 1]. The noise schedule is diffusers' ``DDPMScheduler``; its update is
:func:`ddpm_step`, the scheduler's ``step`` with the step noise passed in (drawn through
:mod:`vita_bench.policies.noise`, the same numbers diffusers draws from the same generators), so
an exported sampler takes that noise as graph inputs.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from diffusers import DDPMScheduler

from vita_bench.errors import UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.common.cache import WeightCache
from vita_bench.policies.common.layers import repeat_each_row
from vita_bench.policies.common.observers import make_observer
from vita_bench.policies.common.unet import ConditionalUnet1d
from vita_bench.policies.dp.configuration import DPConfig


def ddpm_constants(scheduler: DDPMScheduler, t: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The schedule's 0-d tensors one DDPM step at ``t`` uses: alpha-bar at t and at the previous
    step, and the fixed-small variance. Looked up eagerly (diffusers finds the previous step with a
    data-dependent search, which a traced graph cannot hold) and then constants of the step."""
    prev_t = scheduler.previous_timestep(t)
    alpha_prod_t_prev = scheduler.alphas_cumprod[prev_t] if prev_t >= 0 else scheduler.one
    variance = scheduler._get_variance(t) if t > 0 else torch.zeros(())
    return scheduler.alphas_cumprod[t], alpha_prod_t_prev, variance


def ddpm_step(scheduler: DDPMScheduler, model_output: torch.Tensor, t: int, sample: torch.Tensor,
              step_noise: torch.Tensor | None, constants: tuple | None = None) -> torch.Tensor:
    """``scheduler.step(model_output, t, sample).prev_sample`` (fixed-small variance, epsilon or
    sample prediction) with ``step_noise`` as its variance noise (unused at t = 0); the same
    operations in the same order, so the same numbers. ``constants``: :func:`ddpm_constants` of t."""
    alpha_prod_t, alpha_prod_t_prev, variance = constants or ddpm_constants(scheduler, t)
    beta_prod_t, beta_prod_t_prev = 1 - alpha_prod_t, 1 - alpha_prod_t_prev
    current_alpha_t = alpha_prod_t / alpha_prod_t_prev
    current_beta_t = 1 - current_alpha_t
    if scheduler.config.prediction_type == "epsilon":
        x0 = (sample - beta_prod_t ** (0.5) * model_output) / alpha_prod_t ** (0.5)
    else:
        x0 = model_output
    if scheduler.config.clip_sample:
        x0 = x0.clamp(-scheduler.config.clip_sample_range, scheduler.config.clip_sample_range)
    x0_coeff = (alpha_prod_t_prev ** (0.5) * current_beta_t) / beta_prod_t
    sample_coeff = current_alpha_t ** (0.5) * beta_prod_t_prev / beta_prod_t
    prev = x0_coeff * x0 + sample_coeff * sample
    if t > 0:
        prev = prev + (variance ** 0.5) * step_noise
    return prev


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
        self._ddpm_constants = {t: ddpm_constants(self.scheduler, t) for t in self.scheduler.timesteps.tolist()}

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
        films = self.unet.films(repeat_each_row(step_emb, B), features.repeat(K, 1))
        films = [f.view(K, B, -1) for f in films]
        shape = (B, self.spec.horizon, self.spec.action_dim)
        x = noise.randn(*shape, device=features.device, dtype=features.dtype)
        for k, t in enumerate(timesteps):
            out = self.unet.denoise(x, [f[k] for f in films])
            step_noise = noise.randn(*shape, device=features.device, dtype=out.dtype) if t > 0 else None
            x = ddpm_step(self.scheduler, out, t, x, step_noise, self._ddpm_constants[t])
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
