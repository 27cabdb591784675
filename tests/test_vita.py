"""VITA (MLP variant): paper size, the loss terms and their gradients, cached inference, ablations."""

import dataclasses

import pytest
import torch
from helpers.policy import IMAGE_SPEC, PAPER_SPEC, STATE_SPEC, count_params, fit, state_batch

from vita_bench.policies.vita import VITAConfig, VITAPolicy


def tiny_config(**kw):
    base = dict(latent_dim=32, flow_layers=2, decoder_blocks=1, state_hidden_dim=32, time_sinusoid_dim=16)
    return VITAConfig(**{**base, **kw})


def test_paper_size_parameter_count_matches_table_1():
    policy = VITAPolicy(VITAConfig(), PAPER_SPEC)
    total = count_params(policy)
    assert abs(total / 1e6 - 31.09) < 0.005  # the paper: 31.09 M
    parts = {name: count_params(m) for name, m in policy.named_children()}
    assert parts["flow"] == 12_865_024 and parts["action_encoder"] == 4_250_624


def test_loss_decreases_on_a_tiny_batch():
    torch.manual_seed(0)
    policy = VITAPolicy(tiny_config(), STATE_SPEC)
    losses, terms = fit(policy, state_batch(), 60, lr=1e-3)
    assert set(terms) >= {"fm", "flc", "fld", "ae", "enc_nce"}
    assert losses[-1] < 0.5 * losses[0]


def test_fld_gradients_reach_the_observation_encoder():
    torch.manual_seed(0)
    cfg = tiny_config(fm_weight=0.0, ae_weight=0.0, flc_weight=0.0, enc_contrastive_weight=0.0, fld_weight=1.0)
    policy = VITAPolicy(cfg, STATE_SPEC)
    loss, _ = policy.compute_loss(state_batch())
    loss.backward()
    observer_grad = sum(p.grad.abs().sum() for p in policy.observer.parameters())
    flow_grad = sum(p.grad.abs().sum() for p in policy.flow.parameters())
    assert observer_grad > 0 and flow_grad > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in policy.action_encoder.parameters())


def test_image_observer_and_chunk_shape():
    policy = VITAPolicy(tiny_config(), IMAGE_SPEC).eval()
    obs = {"state": torch.randn(3, 2), "image": torch.rand(3, 3, 40, 40)}
    with torch.no_grad():
        assert policy.predict_chunk(obs).shape == (3, 16, 3)


def test_cached_inference_matches_the_differentiable_solver():
    policy = VITAPolicy(tiny_config(), STATE_SPEC).eval()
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
    policy = VITAPolicy(tiny_config(variational=True), STATE_SPEC)
    _, terms = policy.compute_loss(state_batch())
    assert "kl" in terms and terms["kl"] > 0
    from vita_bench.errors import UsageError

    with pytest.raises(UsageError, match="divisible by 16"):
        VITAPolicy(tiny_config(), dataclasses.replace(STATE_SPEC, horizon=12))


def test_backbone_lr_scale_reaches_the_optimizer():
    """`--set backbone_lr_scale=0.25` gives VITA's ResNet its own learning rate (the base's groups)."""
    from vita_bench.policies.config import build_config
    from vita_bench.training.schedule import make_optimizer

    config = build_config(VITAConfig, None, {"backbone_lr_scale": "0.25", "latent_dim": "32", "flow_layers": "1"})
    policy = VITAPolicy(config, IMAGE_SPEC)
    head, backbone = make_optimizer(policy).param_groups
    assert (head["lr"], backbone["lr"]) == (1e-4, 2.5e-5)
    assert {id(p) for p in backbone["params"]} == {id(p) for p in policy.observer.backbone.parameters()}
    assert len(head["params"]) + len(backbone["params"]) == len(list(policy.parameters()))
    assert len(make_optimizer(VITAPolicy(config, STATE_SPEC)).param_groups) == 1  # no backbone in state mode
