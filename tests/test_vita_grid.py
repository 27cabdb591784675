"""VITA's grid variant: 10 x 512 tokens as the flow source, transformer flow net, token latent actions."""

import torch
from helpers.policy import (
    IMAGE_SPEC,
    PAPER_SPEC,
    STATE_SPEC,
    checkpoint_round_trip,
    cli_train_and_eval,
    count_params,
    fit,
    same_actions,
    state_batch,
)

from vita_bench.policies.vita import VITAConfig, VITAPolicy


def tiny(**kw):
    base = dict(variant="grid", latent_dim=32, flow_layers=2, flow_heads=4, state_hidden_dim=32,
                time_sinusoid_dim=16)
    return VITAConfig(**{**base, **kw})


def test_paper_size_parameter_count_and_shapes():
    policy = VITAPolicy(VITAConfig(variant="grid"), PAPER_SPEC).eval()
    total = count_params(policy)
    assert abs(total / 1e6 - 31.80) / 31.80 < 0.02  # Table 1: 31.80 M (ours: 31.95 M)
    assert policy.conditioning_modules() == []
    with torch.no_grad():
        features = policy.encode_observation({"state": torch.randn(1, 21), "image": torch.rand(1, 3, 240, 320)})
        assert features.shape == (1, 10, 512)
        assert policy.action_encoder(torch.randn(1, 16, 21)).shape == (1, 10, 512)
        assert policy.predict_from_features(features).shape == (1, 16, 21)


def test_loss_decreases_and_fld_reaches_the_encoder():
    torch.manual_seed(0)
    policy = VITAPolicy(tiny(), STATE_SPEC)
    losses, terms = fit(policy, state_batch(), 40, lr=1e-3)
    assert set(terms) >= {"fm", "flc", "fld", "ae", "enc_nce"}
    assert losses[-1] < 0.5 * losses[0]

    cfg = tiny(fm_weight=0.0, ae_weight=0.0, flc_weight=0.0, enc_contrastive_weight=0.0)
    policy = VITAPolicy(cfg, STATE_SPEC)
    policy.compute_loss(state_batch())[0].backward()
    assert sum(p.grad.abs().sum() for p in policy.observer.parameters()) > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in policy.action_encoder.parameters())


def test_cached_inference_matches_the_differentiable_solver_and_image_mode():
    policy = VITAPolicy(tiny(), STATE_SPEC).eval()
    z0 = torch.randn(3, 10, 32)
    with torch.no_grad():
        cached = policy.solve(z0)
    torch.testing.assert_close(cached, policy.solve(z0.clone().requires_grad_()).detach())

    policy = VITAPolicy(tiny(variational=True), IMAGE_SPEC)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    _, terms = policy.compute_loss({**obs, "action": torch.randn(2, 16, 3)})
    assert terms["kl"] > 0
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


def test_checkpoint_round_trip_and_cli(pusht_store_path, tmp_path, monkeypatch):
    overrides = {"variant": "grid", "latent_dim": "32", "flow_layers": "1", "flow_heads": "4"}
    assert same_actions(*checkpoint_round_trip("vita", overrides, pusht_store_path, tmp_path))
    cli_train_and_eval("vita", overrides, pusht_store_path, tmp_path, monkeypatch)
