"""FM: paper sizes, training signal, the batched solver, both observation modes, checkpoints, CLI."""

import pytest
import torch

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.fm import FMConfig, FMPolicy
from vita_bench.policies.runner import build_runner
from vita_bench.training.checkpoint import config_to_dict, load_checkpoint, runner_from_checkpoint, save_checkpoint

PAPER = PolicySpec("ThreadNeedle", "image", 21, 21, image_shape=(3, 240, 320), crop_shape=(224, 308))
VARIANTS = ["transformer", "mlp", "unet", "cross"]


def tiny(variant, **kw):
    base = dict(variant=variant, hidden_dim=32, num_layers=2, num_heads=4, time_sinusoid_dim=16, dropout=0.0,
                unet_down_dims=(16, 32, 64), unet_step_embed_dim=16, state_hidden_dim=32)
    return FMConfig(**{**base, **kw})


def state_batch(b=16, s=6, d=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"state": torch.randn(b, s, generator=g), "action": torch.randn(b, 16, d, generator=g),
            "action_is_pad": torch.zeros(b, 16, dtype=torch.bool)}


def count(modules):
    return sum(p.numel() for m in modules for p in m.parameters())


@pytest.mark.parametrize("variant, total_m, cond_m", [
    ("transformer", 31.16, 6.58), ("mlp", 32.20, 11.82), ("unet", 84.05, 11.33), ("cross", 29.06, 4.47)])
def test_paper_size_parameter_counts(variant, total_m, cond_m):
    policy = FMPolicy(FMConfig(variant=variant), PAPER)
    assert abs(count([policy]) / 1e6 - total_m) / total_m < 0.02  # Table 1
    assert round(count(policy.conditioning_modules()) / 1e6, 2) == cond_m  # conditioning-params table
    if variant != "cross":
        assert round(count([policy]) / 1e6, 2) == total_m


@pytest.mark.parametrize("variant", VARIANTS)
def test_loss_decreases_and_batched_solver_matches_step_by_step(variant):
    torch.manual_seed(0)
    policy = FMPolicy(tiny(variant), PolicySpec("PushT", "state", 2, 6))
    batch = state_batch()
    opt = torch.optim.AdamW(policy.parameters(), lr=2e-3)
    losses = []
    for _ in range(60):
        loss, terms = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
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
    spec = PolicySpec("PushT", "image", 3, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))
    policy = FMPolicy(tiny(variant), spec)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    loss, _ = policy.compute_loss({**obs, "action": torch.randn(2, 16, 3)})
    loss.backward()
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


def test_backbone_learning_rate_scale():
    from vita_bench.training.schedule import make_optimizer

    spec = PolicySpec("PushT", "image", 2, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))
    policy = FMPolicy(tiny("transformer", backbone_lr_scale=0.5), spec)
    assert [g["lr"] for g in make_optimizer(policy).param_groups] == [1e-4, 5e-5]  # default scale 1: same lr


def test_bad_variant_is_a_usage_error():
    from vita_bench.errors import UsageError

    with pytest.raises(UsageError, match="valid variants: transformer, mlp, unet, cross"):
        FMPolicy(FMConfig(variant="nope"), PolicySpec("PushT", "state", 2, 6))


def test_checkpoint_round_trip(pusht_store_path, tmp_path):
    stats = EpisodeStore.load(pusht_store_path).attrs["stats"]
    overrides = {"hidden_dim": "32", "num_layers": "1", "num_heads": "4", "state_hidden_dim": "32"}
    runner = build_runner("fm", "PushT", "state", stats, "cpu", overrides).eval()
    payload = {"policy": "fm", "config": config_to_dict(runner.policy.config), "task": "PushT", "obs_mode": "state",
               "stats": stats, "model": runner.state_dict()}
    restored = runner_from_checkpoint(load_checkpoint(save_checkpoint(tmp_path / "fm.pt", payload)))
    obs = {"state": torch.randn(2, runner.spec.state_dim).numpy()}
    torch.manual_seed(3)
    a = runner.predict_actions(obs)
    torch.manual_seed(3)
    b = restored.predict_actions(obs)
    assert a.shape == (2, 8, 2) and (a == b).all()


def test_cli_train_and_eval(pusht_store_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["--policy", "fm", "--task", "PushT", "--obs", "state", "--demos-path", str(pusht_store_path),
            "--preset", "cpu", "--set", "hidden_dim=32", "--set", "num_layers=1", "--set", "state_hidden_dim=32",
            "--quiet"]
    assert main(["train", *args, "--steps", "3", "--batch-size", "8", "--eval-every", "0"]) == 0
    assert main(["eval", *args, "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
