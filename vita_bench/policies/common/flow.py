"""Flow-matching pieces: minibatch OT pairing, interpolation paths and the Euler solver."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import ot
import torch


def ot_pair_indices(x0: torch.Tensor, x1: torch.Tensor, generator: torch.Generator | None = None):
    """Re-pair a minibatch by the exact OT plan (squared Euclidean cost, uniform marginals).

    As torchcfm's exact OT-CFM: B index pairs (i, j) are drawn with replacement from the plan, so
    pairs can repeat and some samples drop out of a step. Computed on detached CPU copies.
    """
    a = x0.detach().flatten(1).double().cpu()
    b = x1.detach().flatten(1).double().cpu()
    cost = torch.cdist(a, b).pow(2).numpy()
    n = len(a)
    if not np.isfinite(cost).all():  # a diverged run's latents: keep the pairs, so its loss is non-finite
        identity = torch.arange(n)  # and the trainer stops it in one line (the OT solver has no plan)
        return identity.to(x0.device), identity.to(x1.device)
    plan = ot.emd(np.full(n, 1.0 / n), np.full(n, 1.0 / n), cost)
    probs = torch.from_numpy(plan.reshape(-1)).clamp_min(0)
    flat = torch.multinomial(probs / probs.sum(), n, replacement=True, generator=generator)
    i, j = flat // n, flat % n
    return i.to(x0.device), j.to(x0.device)


def linear_path(x0: torch.Tensor, x1: torch.Tensor, t: torch.Tensor, sigma: float = 0.0):
    """x_t = t x1 + (1 - t) x0 (+ sigma noise) and the target velocity x1 - x0."""
    tb = t.view(-1, *([1] * (x0.dim() - 1)))
    xt = tb * x1 + (1 - tb) * x0
    if sigma > 0:
        xt = xt + sigma * torch.randn_like(xt)
    return xt, x1 - x0


def euler_integrate(
    velocity: Callable[[torch.Tensor, torch.Tensor], torch.Tensor], z0: torch.Tensor, steps: int
) -> torch.Tensor:
    """z <- z + dt v(z, t_k), t_k = k / steps for k = 0..steps-1 (never evaluated at t = 1).

    Differentiable: run it with autograd on and gradients reach ``z0`` and the velocity net.
    Every sample shares t_k, so ``velocity`` gets a (1,) time tensor that it must broadcast: time
    embeddings are computed once per step, not once per sample.
    """
    z, dt = z0, 1.0 / steps
    for k in range(steps):
        t = torch.full((1,), k * dt, device=z.device, dtype=z.dtype)
        z = z + dt * velocity(z, t)
    return z


def info_nce(a: torch.Tensor, b: torch.Tensor, temperature: float = 0.07) -> torch.Tensor:
    """Symmetric InfoNCE between paired rows of ``a`` and ``b`` (fixed temperature)."""
    a = torch.nn.functional.normalize(a.flatten(1), dim=-1)
    b = torch.nn.functional.normalize(b.flatten(1), dim=-1)
    logits = a @ b.T / temperature
    labels = torch.arange(len(a), device=a.device)
    ce = torch.nn.functional.cross_entropy
    return 0.5 * (ce(logits, labels) + ce(logits.T, labels))
