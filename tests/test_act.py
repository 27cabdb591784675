"""ACT: CVAE behaviour (KL only with actions, z = 0 at inference), masked L1, modes, checkpoints, CLI."""

import pytest
import torch
from helpers.policy import PAPER_SPEC, STATE_SPEC, checkpoint_round_trip, cli_train_and_eval, fit, same_actions

from vita_bench.policies.act import ACTConfig, ACTPolicy
from vita_bench.policies.base import PolicySpec
from vita_bench.training.schedule import make_optimizer


def tiny(**kw):
    base = dict(dim_model=32, n_heads=4, dim_feedforward=64, n_encoder_layers=1, n_vae_encoder_layers=1,
                state_hidden_dim=32, dropout=0.0)
    return ACTConfig(**{**base, **kw})


def batch(b=8, s=6, d=2, seed=0, image=False):
    g = torch.Generator().manual_seed(seed)
    out = {"state": torch.randn(b, s, generator=g), "action": torch.randn(b, 16, d, generator=g),
           "action_is_pad": torch.zeros(b, 16, dtype=torch.bool)}
    out["action_is_pad"][:, 12:] = True
    if image:
        out["image"] = torch.rand(b, 3, 40, 40, generator=g)
    return out


def test_paper_size_model_and_optimizer():
    policy = ACTPolicy(ACTConfig(), PAPER_SPEC)
    cfg = policy.config
    assert (cfg.dim_model, cfg.n_heads, cfg.dim_feedforward, cfg.n_encoder_layers, cfg.n_decoder_layers) == (
        512, 8, 3200, 4, 1)
    assert (cfg.latent_dim, cfg.n_vae_encoder_layers, cfg.kl_weight, cfg.warmup_steps) == (32, 4, 10.0, 2000)
    opt = make_optimizer(policy)
    assert type(opt) is torch.optim.Adam
    assert [g["lr"] for g in opt.param_groups] == [1e-5, pytest.approx(1e-6)]
    with torch.no_grad():
        features = policy.eval().encode_observation({"state": torch.randn(1, 21), "image": torch.rand(1, 3, 240, 320)})
        assert features["visual"].shape == (1, 512, 7, 10)  # the layer-4 map of the 224x308 crop: 70 tokens
        assert policy.predict_from_features(features).shape == (1, 16, 21)
    encoder = {id(p) for p in policy.observer.parameters()}
    assert all(id(p) not in encoder for m in policy.conditioning_modules() for p in m.parameters())


@pytest.mark.parametrize("image", [False, True])
def test_loss_decreases_kl_only_with_actions(image):
    torch.manual_seed(0)
    spec = PolicySpec("PushT", "image" if image else "state", 2, 6,
                      image_shape=(3, 40, 40) if image else None, crop_shape=(32, 32) if image else None)
    policy = ACTPolicy(tiny(), spec)
    b = batch(b=4 if image else 8, image=image)
    losses, terms = fit(policy, b, 25 if image else 40, lr=1e-3, optimizer=torch.optim.Adam)
    assert set(terms) == {"l1", "kl"} and losses[-1] < 0.5 * losses[0]

    policy.eval()
    with torch.no_grad():
        features = policy.encode_observation(b)
        chunk, mu, logvar = policy.forward_chunk(features)
        assert mu is None and logvar is None  # no actions: no posterior, z = 0
        z0 = policy.forward_chunk(features)[0]
        assert torch.equal(chunk, z0) and chunk.shape == (len(b["state"]), 16, 2)
        with_actions = policy.forward_chunk(features, b["action"], b["action_is_pad"])
        assert with_actions[1].shape == (len(b["state"]), 32)


def test_padded_actions_are_masked_out_of_the_l1():
    torch.manual_seed(0)
    policy = ACTPolicy(tiny(use_vae=False), STATE_SPEC)
    b = batch()
    loss, terms = policy.compute_loss(b)
    assert "kl" not in terms
    b2 = {**b, "action": b["action"].clone()}
    b2["action"][:, 12:] += 100.0  # only padded steps change
    assert policy.compute_loss(b2)[0].item() == pytest.approx(loss.item())


OVERRIDES = {"dim_model": "32", "dim_feedforward": "64", "state_hidden_dim": "32"}


def test_checkpoint_round_trip(pusht_store_path, tmp_path):
    assert same_actions(*checkpoint_round_trip("act", OVERRIDES, pusht_store_path, tmp_path))


def test_cli_train_and_eval(pusht_store_path, tmp_path, monkeypatch):
    cli_train_and_eval("act", OVERRIDES, pusht_store_path, tmp_path, monkeypatch)
