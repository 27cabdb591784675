"""Optimizer and learning-rate schedule from a policy's config."""

from __future__ import annotations

import math

import torch

from vita_bench.policies.base import Policy

OPTIMIZERS = {"adamw": torch.optim.AdamW, "adam": torch.optim.Adam}


def make_optimizer(policy: Policy) -> torch.optim.Optimizer:
    cfg = policy.config
    groups = policy.parameter_groups(cfg.lr)
    # fused: one kernel for the whole update where torch has it (CPU and CUDA): on a 2-core EPYC the
    # state VITA's AdamW step took 1.1 ms fused against 3.9 ms with foreach kernels (a Python loop over
    # tensors, PyTorch's own CPU default, is slower still); elsewhere foreach.
    devices = {p.device.type for group in groups for p in group["params"]}
    kernel = {"fused": True} if devices <= FUSED_DEVICES else {"foreach": True}
    return OPTIMIZERS[cfg.optimizer](groups, lr=cfg.lr, betas=tuple(cfg.betas), eps=cfg.eps,
                                     weight_decay=cfg.weight_decay, **kernel)


FUSED_DEVICES = {"cpu", "cuda"}


def warmup_cosine(optimizer: torch.optim.Optimizer, warmup_steps: int, total_steps: int):
    """Linear warm-up from 0, then cosine decay to 0 at ``total_steps`` (diffusers' ``cosine``)."""

    def factor(step: int) -> float:
        if step < warmup_steps:
            return step / max(1, warmup_steps)
        progress = (step - warmup_steps) / max(1, total_steps - warmup_steps)
        return max(0.0, 0.5 * (1.0 + math.cos(math.pi * min(progress, 1.0))))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
