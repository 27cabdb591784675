"""In-domain pretraining of the image trunk with privileged supervision (``trunk_pretrain_steps``).

A simulator knows what a camera frame shows: every demo frame has its ``environment_state``
(object poses). Before the policy trains, the trunk, the observer's pooling and a linear head
regress that state (standardized with the store's statistics) from the frame, with the crops
the policy will train on. The head is then dropped; the trunk and pooling stay as the policy's
initialization (frozen and cached with ``frozen_backbone``, else trained on).

The frames of a step are drawn by ``(seed, step)``, like the policy's batches, so a run's
pretrained trunk is a function of its identity.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.datasets.store import EpisodeStore
from vita_bench.progress import progress_bar
from vita_bench.training.schedule import warmup_cosine

STREAM = 0x7072  # keeps the pretraining draws apart from the policy's batches of the same (seed, step)


def standardized_state(store: EpisodeStore) -> np.ndarray:
    stats = store.attrs["stats"]["environment_state"]
    mean, std = np.asarray(stats["mean"], np.float32), np.asarray(stats["std"], np.float32)
    return (np.asarray(store.data["environment_state"], np.float32) - mean) / np.maximum(std, 1e-6)


def pretrain_trunk(runner, store: EpisodeStore, steps: int, batch_size: int, seed: int, progress: bool = False,
                   say: Callable[[str], None] = print) -> float:
    """Train ``runner``'s image trunk and pooling to regress ``environment_state``; returns the
    mean loss of the last tenth of the steps. Its random draws (head init, crops) come from a stream
    of its own seeded by ``seed``, so the policy's stream is the same with or without it."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(np.random.default_rng([seed, STREAM]).integers(2**62))
        return _pretrain(runner, store, steps, batch_size, seed, progress, say)


def _pretrain(runner, store, steps, batch_size, seed, progress, say) -> float:
    observer = runner.policy.observer
    config = runner.policy.config
    target = standardized_state(store)
    images = store.data["img"]
    frozen = [p for p in observer.backbone.parameters() if not p.requires_grad]
    for p in frozen:  # a frozen trunk is frozen for the policy, after this
        p.requires_grad_(True)
    probe = observer.pooled(observer.trunk_map(torch.zeros(1, 3, *images.shape[1:3], device=runner.device)))
    head = nn.Linear(probe.shape[-1], target.shape[-1]).to(runner.device)
    params = [*observer.backbone.parameters(), *(observer.pool.parameters() if observer.pool else []),
              *head.parameters()]
    optimizer = torch.optim.AdamW(params, lr=config.lr, weight_decay=config.weight_decay)
    schedule = warmup_cosine(optimizer, min(config.warmup_steps, steps // 10), steps)
    was_training = observer.training
    observer.train()
    losses, start = [], time.perf_counter()
    try:
        for step in progress_bar(range(steps), desc="privileged pretraining", unit="step", disable=not progress):
            rows = np.sort(np.random.default_rng([seed, step, STREAM]).integers(0, len(images), batch_size))
            frames = torch.as_tensor(np.asarray(images[rows]), device=runner.device)
            fmap = observer.trunk_map(frames.permute(0, 3, 1, 2).float().div_(255.0))
            loss = F.mse_loss(head(observer.pooled(fmap)), torch.as_tensor(target[rows], device=runner.device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if config.grad_clip_norm:
                torch.nn.utils.clip_grad_norm_(params, config.grad_clip_norm)
            optimizer.step()
            schedule.step()
            losses.append(float(loss.detach()))
    finally:
        observer.train(was_training)
        for p in frozen:
            p.requires_grad_(False)
    tail = float(np.mean(losses[-max(1, steps // 10):]))
    say(f"privileged pretraining: {steps} steps, environment_state MSE {losses[0]:.3f} -> {tail:.3f} "
        f"(standardized), {time.perf_counter() - start:.0f} s")
    return tail
