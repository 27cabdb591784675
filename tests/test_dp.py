"""DP: paper sizes, DDPM training and the clipped 10-step sampler, both modes, checkpoints, CLI."""

import pytest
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
)

from vita_bench.policies.dp import DPConfig, DPPolicy
from vita_bench.training.schedule import make_optimizer


def tiny(**kw):
    return DPConfig(**{**dict(down_dims=(16, 32, 64), step_embed_dim=16, state_hidden_dim=32), **kw})


def test_paper_size_parameter_counts_and_optimizer():
    policy = DPPolicy(DPConfig(), PAPER_SPEC)
    assert round(count_params(policy) / 1e6, 2) == 81.82  # Table 1
    assert round(count_params(*policy.conditioning_modules()) / 1e6, 2) == 9.49  # the FiLM layers
    assert policy.normalization == "min_max"
    opt = make_optimizer(policy)
    assert isinstance(opt, torch.optim.Adam) and not isinstance(opt, torch.optim.AdamW)
    head, backbone = opt.param_groups
    assert head["lr"] == 1e-4 and backbone["lr"] == pytest.approx(1e-5) and head["betas"] == (0.95, 0.999)
    assert count_params(policy.observer.backbone) == sum(p.numel() for p in backbone["params"])


def test_scheduler_is_the_papers():
    policy = DPPolicy(tiny(), STATE_SPEC)
    s = policy.scheduler
    assert s.config.num_train_timesteps == 100 and s.config.beta_schedule == "squaredcos_cap_v2"
    assert s.timesteps.tolist() == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]


def test_loss_decreases_and_samples_are_clipped():
    torch.manual_seed(0)
    policy = DPPolicy(tiny(), STATE_SPEC)
    g = torch.Generator().manual_seed(0)
    batch = {"state": torch.randn(16, 6, generator=g), "action": torch.rand(16, 16, 2, generator=g) * 2 - 1}
    losses, terms = fit(policy, batch, 60, lr=2e-3, optimizer=torch.optim.Adam)
    assert set(terms) == {"diffusion"}
    assert sum(losses[-10:]) < 0.8 * sum(losses[:10])
    policy.eval()
    with torch.no_grad():
        chunk = policy.predict_chunk({"state": 5 * torch.randn(8, 6)})
    assert chunk.shape == (8, 16, 2)
    assert chunk.abs().max() <= 1.0 + 1e-6  # the final step returns the clipped x0


def test_image_mode_and_wide_unet():
    policy = DPPolicy(tiny(down_dims=(32, 64, 128)), IMAGE_SPEC)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    loss, _ = policy.compute_loss({**obs, "action": torch.rand(2, 16, 3)})
    loss.backward()
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


OVERRIDES = {"down_dims": "16,32,64", "step_embed_dim": "16", "state_hidden_dim": "32"}


def test_checkpoint_round_trip(pusht_store_path, tmp_path):
    runner, restored = checkpoint_round_trip("dp", OVERRIDES, pusht_store_path, tmp_path)
    assert restored.policy.config.down_dims == (16, 32, 64)
    assert same_actions(runner, restored)


def test_cli_train_and_eval(pusht_store_path, tmp_path, monkeypatch):
    cli_train_and_eval("dp", OVERRIDES, pusht_store_path, tmp_path, monkeypatch)
