import dataclasses

import pytest
import torch

from vita_bench.policies.base import PolicySpec
from vita_bench.policies.vita import VITAConfig, VITAPolicy


def tiny_config(**kw):
    base = dict(latent_dim=32, flow_layers=2, decoder_blocks=1, state_hidden_dim=32, time_sinusoid_dim=16)
    return VITAConfig(**{**base, **kw})


def state_batch(b=16, s=6, d=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"state": torch.randn(b, s, generator=g), "action": torch.randn(b, 16, d, generator=g),
            "action_is_pad": torch.zeros(b, 16, dtype=torch.bool)}


def test_paper_size_parameter_count_matches_table_1():
    spec = PolicySpec("ThreadNeedle", "image", action_dim=21, state_dim=21, image_shape=(3, 240, 320),
                      crop_shape=(224, 308))
    policy = VITAPolicy(VITAConfig(), spec)
    total = sum(p.numel() for p in policy.parameters())
    assert abs(total / 1e6 - 31.09) < 0.005  # the paper: 31.09 M
    parts = {name: sum(p.numel() for p in m.parameters()) for name, m in policy.named_children()}
    assert parts["flow"] == 12_865_024 and parts["action_encoder"] == 4_250_624


def test_loss_decreases_on_a_tiny_batch():
    torch.manual_seed(0)
    policy = VITAPolicy(tiny_config(), PolicySpec("PushT", "state", 2, 6))
    batch = state_batch()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    losses = []
    for _ in range(60):
        loss, terms = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert set(terms) >= {"fm", "flc", "fld", "ae", "enc_nce"}
    assert losses[-1] < 0.5 * losses[0]


def test_fld_gradients_reach_the_observation_encoder():
    torch.manual_seed(0)
    cfg = tiny_config(fm_weight=0.0, ae_weight=0.0, flc_weight=0.0, enc_contrastive_weight=0.0, fld_weight=1.0)
    policy = VITAPolicy(cfg, PolicySpec("PushT", "state", 2, 6))
    loss, _ = policy.compute_loss(state_batch())
    loss.backward()
    observer_grad = sum(p.grad.abs().sum() for p in policy.observer.parameters())
    flow_grad = sum(p.grad.abs().sum() for p in policy.flow.parameters())
    assert observer_grad > 0 and flow_grad > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in policy.action_encoder.parameters())


def test_image_observer_and_chunk_shape():
    spec = PolicySpec("PushT", "image", 2, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))
    policy = VITAPolicy(tiny_config(), spec).eval()
    obs = {"state": torch.randn(3, 2), "image": torch.rand(3, 3, 40, 40)}
    with torch.no_grad():
        assert policy.predict_chunk(obs).shape == (3, 16, 2)


def test_cached_inference_matches_the_differentiable_solver():
    policy = VITAPolicy(tiny_config(), PolicySpec("PushT", "state", 2, 6)).eval()
    z0 = torch.randn(4, 32)
    with torch.no_grad():
        cached = policy.solve(z0)
    reference = policy.solve(z0.requires_grad_())  # grad mode: the generic Euler path
    torch.testing.assert_close(cached, reference.detach())
    # Weights change -> the cache follows.
    with torch.no_grad():
        for p in policy.flow.time.parameters():
            p.mul_(1.5)
        torch.testing.assert_close(policy.solve(z0), policy.solve(z0.detach().requires_grad_()).detach())


def test_variational_ablation_adds_kl_and_horizon_check():
    policy = VITAPolicy(tiny_config(variational=True), PolicySpec("PushT", "state", 2, 6))
    _, terms = policy.compute_loss(state_batch())
    assert "kl" in terms and terms["kl"] > 0
    from vita_bench.errors import UsageError

    with pytest.raises(UsageError, match="divisible by 16"):
        VITAPolicy(tiny_config(), dataclasses.replace(PolicySpec("PushT", "state", 2, 6), horizon=12))
