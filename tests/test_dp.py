"""DP: paper sizes, DDPM training and the clipped 10-step sampler, both modes, checkpoints, CLI."""

import pytest
import torch

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.dp import DPConfig, DPPolicy
from vita_bench.policies.runner import build_runner
from vita_bench.training.checkpoint import config_to_dict, load_checkpoint, runner_from_checkpoint, save_checkpoint
from vita_bench.training.schedule import make_optimizer


def tiny(**kw):
    return DPConfig(**{**dict(down_dims=(16, 32, 64), step_embed_dim=16, state_hidden_dim=32), **kw})


def count(modules):
    return sum(p.numel() for m in modules for p in m.parameters())


def test_paper_size_parameter_counts_and_optimizer():
    spec = PolicySpec("ThreadNeedle", "image", 21, 21, image_shape=(3, 240, 320), crop_shape=(224, 308))
    policy = DPPolicy(DPConfig(), spec)
    assert round(count([policy]) / 1e6, 2) == 81.82  # Table 1
    assert round(count(policy.conditioning_modules()) / 1e6, 2) == 9.49  # the FiLM layers
    assert policy.normalization == "min_max"
    opt = make_optimizer(policy)
    assert isinstance(opt, torch.optim.Adam) and not isinstance(opt, torch.optim.AdamW)
    head, backbone = opt.param_groups
    assert head["lr"] == 1e-4 and backbone["lr"] == pytest.approx(1e-5) and head["betas"] == (0.95, 0.999)
    assert count([policy.observer.backbone]) == sum(p.numel() for p in backbone["params"])


def test_scheduler_is_the_papers():
    policy = DPPolicy(tiny(), PolicySpec("PushT", "state", 2, 6))
    s = policy.scheduler
    assert s.config.num_train_timesteps == 100 and s.config.beta_schedule == "squaredcos_cap_v2"
    assert s.timesteps.tolist() == [90, 80, 70, 60, 50, 40, 30, 20, 10, 0]


def test_loss_decreases_and_samples_are_clipped():
    torch.manual_seed(0)
    policy = DPPolicy(tiny(), PolicySpec("PushT", "state", 2, 6))
    g = torch.Generator().manual_seed(0)
    batch = {"state": torch.randn(16, 6, generator=g), "action": torch.rand(16, 16, 2, generator=g) * 2 - 1}
    opt = torch.optim.Adam(policy.parameters(), lr=2e-3)
    losses = []
    for _ in range(60):
        loss, terms = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert set(terms) == {"diffusion"}
    assert sum(losses[-10:]) < 0.8 * sum(losses[:10])
    policy.eval()
    with torch.no_grad():
        chunk = policy.predict_chunk({"state": 5 * torch.randn(8, 6)})
    assert chunk.shape == (8, 16, 2)
    assert chunk.abs().max() <= 1.0 + 1e-6  # the final step returns the clipped x0


def test_image_mode_and_wide_unet():
    spec = PolicySpec("PushT", "image", 3, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))
    policy = DPPolicy(tiny(down_dims=(32, 64, 128)), spec)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    loss, _ = policy.compute_loss({**obs, "action": torch.rand(2, 16, 3)})
    loss.backward()
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


def test_checkpoint_round_trip(pusht_store_path, tmp_path):
    stats = EpisodeStore.load(pusht_store_path).attrs["stats"]
    runner = build_runner("dp", "PushT", "state", stats, "cpu", {"down_dims": "16,32,64", "step_embed_dim": "16"})
    payload = {"policy": "dp", "config": config_to_dict(runner.policy.config), "task": "PushT", "obs_mode": "state",
               "stats": stats, "model": runner.eval().state_dict()}
    restored = runner_from_checkpoint(load_checkpoint(save_checkpoint(tmp_path / "dp.pt", payload)))
    assert restored.policy.config.down_dims == (16, 32, 64)
    obs = {"state": torch.randn(2, runner.spec.state_dim).numpy()}
    torch.manual_seed(3)
    a = runner.predict_actions(obs)
    torch.manual_seed(3)
    assert (a == restored.predict_actions(obs)).all() and a.shape == (2, 8, 2)


def test_cli_train_and_eval(pusht_store_path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["--policy", "dp", "--task", "PushT", "--obs", "state", "--demos-path", str(pusht_store_path),
            "--preset", "cpu", "--set", "down_dims=16,32,64", "--set", "state_hidden_dim=32", "--quiet"]
    assert main(["train", *args, "--steps", "3", "--batch-size", "8", "--eval-every", "0"]) == 0
    assert main(["eval", *args, "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
