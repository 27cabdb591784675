"""FM: paper sizes, training signal, the batched solver, both observation modes, checkpoints, CLI."""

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
    state_batch,
)

from vita_bench.policies.fm import FMConfig, FMPolicy

VARIANTS = ["transformer", "mlp", "unet", "cross"]


def tiny(variant, **kw):
    base = dict(variant=variant, hidden_dim=32, num_layers=2, num_heads=4, time_sinusoid_dim=16, dropout=0.0,
                unet_down_dims=(16, 32, 64), unet_step_embed_dim=16, state_hidden_dim=32)
    return FMConfig(**{**base, **kw})


@pytest.mark.parametrize("variant, total_m, cond_m", [
    ("transformer", 31.16, 6.58), ("mlp", 32.20, 11.82), ("unet", 84.05, 11.33), ("cross", 29.06, 4.47)])
def test_paper_size_parameter_counts(variant, total_m, cond_m):
    policy = FMPolicy(FMConfig(variant=variant), PAPER_SPEC)
    assert abs(count_params(policy) / 1e6 - total_m) / total_m < 0.02  # Table 1
    assert round(count_params(*policy.conditioning_modules()) / 1e6, 2) == cond_m  # conditioning-params table
    if variant != "cross":
        assert round(count_params(policy) / 1e6, 2) == total_m


@pytest.mark.parametrize("variant", VARIANTS)
def test_loss_decreases_and_batched_solver_matches_step_by_step(variant):
    torch.manual_seed(0)
    policy = FMPolicy(tiny(variant), STATE_SPEC)
    losses, terms = fit(policy, state_batch(), 60, lr=2e-3)
    assert set(terms) == {"fm"}
    assert sum(losses[-10:]) < 0.8 * sum(losses[:10])

    policy.eval()
    with torch.no_grad():
        features = policy.encode_observation({"state": torch.randn(3, 6)})
        torch.manual_seed(1)
        fast = policy.predict_from_features(features)
        torch.manual_seed(1)
        z = torch.randn(3, 16, 2)
        for k in range(6):  # the plain Euler loop, contexts recomputed at every step
            z = z + policy.velocity(z, torch.full((3,), k / 6), features) / 6
    assert fast.shape == (3, 16, 2)
    torch.testing.assert_close(fast, z)


@pytest.mark.parametrize("variant", VARIANTS)
def test_image_mode_chunk_shape(variant):
    policy = FMPolicy(tiny(variant), IMAGE_SPEC)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    loss, _ = policy.compute_loss({**obs, "action": torch.randn(2, 16, 3)})
    loss.backward()
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


def test_backbone_learning_rate_scale():
    from vita_bench.training.schedule import make_optimizer

    policy = FMPolicy(tiny("transformer", backbone_lr_scale=0.5), IMAGE_SPEC)
    assert [g["lr"] for g in make_optimizer(policy).param_groups] == [1e-4, 5e-5]  # default scale 1: same lr


def test_bad_variant_is_a_usage_error():
    from vita_bench.errors import UsageError

    with pytest.raises(UsageError, match="bad value 'nope' for variant; valid values: transformer, mlp, unet, cross"):
        FMConfig(variant="nope")  # refused by the config itself, before any policy or demo exists


OVERRIDES = {"hidden_dim": "32", "num_layers": "1", "num_heads": "4", "state_hidden_dim": "32"}


def test_checkpoint_round_trip(pusht_store_path, tmp_path):
    assert same_actions(*checkpoint_round_trip("fm", OVERRIDES, pusht_store_path, tmp_path))


def test_cli_train_and_eval(pusht_store_path, tmp_path, monkeypatch):
    cli_train_and_eval("fm", OVERRIDES, pusht_store_path, tmp_path, monkeypatch)
