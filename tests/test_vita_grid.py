"""VITA's grid variant: 10 x 512 tokens as the flow source, transformer flow net, token latent actions."""

import torch

from vita_bench.cli import main
from vita_bench.datasets.store import EpisodeStore
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.runner import build_runner
from vita_bench.policies.vita import VITAConfig, VITAPolicy
from vita_bench.training.checkpoint import config_to_dict, load_checkpoint, runner_from_checkpoint, save_checkpoint


def tiny(**kw):
    base = dict(variant="grid", latent_dim=32, flow_layers=2, flow_heads=4, state_hidden_dim=32,
                time_sinusoid_dim=16)
    return VITAConfig(**{**base, **kw})


def state_batch(b=16, s=6, d=2, seed=0):
    g = torch.Generator().manual_seed(seed)
    return {"state": torch.randn(b, s, generator=g), "action": torch.randn(b, 16, d, generator=g),
            "action_is_pad": torch.zeros(b, 16, dtype=torch.bool)}


def test_paper_size_parameter_count_and_shapes():
    spec = PolicySpec("ThreadNeedle", "image", 21, 21, image_shape=(3, 240, 320), crop_shape=(224, 308))
    policy = VITAPolicy(VITAConfig(variant="grid"), spec).eval()
    total = sum(p.numel() for p in policy.parameters())
    assert abs(total / 1e6 - 31.80) / 31.80 < 0.02  # Table 1: 31.80 M (ours: 31.95 M)
    assert policy.conditioning_modules() == []
    with torch.no_grad():
        features = policy.encode_observation({"state": torch.randn(1, 21), "image": torch.rand(1, 3, 240, 320)})
        assert features.shape == (1, 10, 512)
        assert policy.action_encoder(torch.randn(1, 16, 21)).shape == (1, 10, 512)
        assert policy.predict_from_features(features).shape == (1, 16, 21)


def test_loss_decreases_and_fld_reaches_the_encoder():
    torch.manual_seed(0)
    policy = VITAPolicy(tiny(), PolicySpec("PushT", "state", 2, 6))
    batch = state_batch()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-3)
    losses = []
    for _ in range(40):
        loss, terms = policy.compute_loss(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert set(terms) >= {"fm", "flc", "fld", "ae", "enc_nce"}
    assert losses[-1] < 0.5 * losses[0]

    cfg = tiny(fm_weight=0.0, ae_weight=0.0, flc_weight=0.0, enc_contrastive_weight=0.0)
    policy = VITAPolicy(cfg, PolicySpec("PushT", "state", 2, 6))
    policy.compute_loss(state_batch())[0].backward()
    assert sum(p.grad.abs().sum() for p in policy.observer.parameters()) > 0
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in policy.action_encoder.parameters())


def test_cached_inference_matches_the_differentiable_solver_and_image_mode():
    policy = VITAPolicy(tiny(), PolicySpec("PushT", "state", 2, 6)).eval()
    z0 = torch.randn(3, 10, 32)
    with torch.no_grad():
        cached = policy.solve(z0)
    torch.testing.assert_close(cached, policy.solve(z0.clone().requires_grad_()).detach())

    spec = PolicySpec("PushT", "image", 3, 2, image_shape=(3, 40, 40), crop_shape=(32, 32))
    policy = VITAPolicy(tiny(variational=True), spec)
    obs = {"state": torch.randn(2, 2), "image": torch.rand(2, 3, 40, 40)}
    _, terms = policy.compute_loss({**obs, "action": torch.randn(2, 16, 3)})
    assert terms["kl"] > 0
    with torch.no_grad():
        assert policy.eval().predict_chunk(obs).shape == (2, 16, 3)


def test_checkpoint_round_trip_and_cli(pusht_store_path, tmp_path, monkeypatch):
    stats = EpisodeStore.load(pusht_store_path).attrs["stats"]
    overrides = {"variant": "grid", "latent_dim": "32", "flow_layers": "1", "flow_heads": "4"}
    runner = build_runner("vita", "PushT", "state", stats, "cpu", overrides).eval()
    payload = {"policy": "vita", "config": config_to_dict(runner.policy.config), "task": "PushT",
               "obs_mode": "state", "stats": stats, "model": runner.state_dict()}
    restored = runner_from_checkpoint(load_checkpoint(save_checkpoint(tmp_path / "vita.pt", payload)))
    obs = {"state": torch.randn(2, runner.spec.state_dim).numpy()}
    assert (runner.predict_actions(obs) == restored.predict_actions(obs)).all()

    monkeypatch.chdir(tmp_path)
    args = ["--policy", "vita", "--task", "PushT", "--obs", "state", "--demos-path", str(pusht_store_path),
            "--preset", "cpu", *[a for k, v in overrides.items() for a in ("--set", f"{k}={v}")], "--quiet"]
    assert main(["train", *args, "--steps", "3", "--batch-size", "8", "--eval-every", "0"]) == 0
    assert main(["eval", *args, "--episodes", "2", "--envs", "2", "--vectorization", "sync"]) == 0
