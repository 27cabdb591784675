"""Privileged in-domain pretraining: the trunk learns to regress environment_state from the demo
frames, as a function of the run's seed; a frozen trunk stays frozen for the policy and its feature
cache is that of the pretrained trunk; a training run with it completes."""

import numpy as np
import pytest
import torch
from helpers.stores import random_walk_store

from vita_bench.errors import UsageError
from vita_bench.policies.config import build_config, canonical_overrides
from vita_bench.policies.runner import build_runner
from vita_bench.policies.vita import VITAPolicy
from vita_bench.runspec import DemoSpec, RunSpec
from vita_bench.training.feature_cache import cache_identity
from vita_bench.training.privileged import pretrain_trunk
from vita_bench.training.trainer import TrainOptions, train

TINY = {"conv_channels": "8,8,8", "spatial_keypoints": "4", "latent_dim": "32", "flow_layers": "1",
        "state_hidden_dim": "32"}


@pytest.fixture(scope="module")
def store():
    return random_walk_store(n_episodes=2, steps=12)


def runner_of(store, **extra):
    torch.manual_seed(0)
    return build_runner("vita", "PushT", "image", store.attrs["stats"], "cpu", {**TINY, **extra})


def trunk_weights(runner):
    return torch.cat([p.detach().flatten() for p in runner.policy.observer.backbone.parameters()])


def test_pretraining_lowers_the_state_error_and_is_a_function_of_the_seed(store):
    said = []
    runs = [runner_of(store, frozen_backbone="true", trunk_pretrain_steps="60") for _ in range(3)]
    before = trunk_weights(runs[0])
    pretrain_trunk(runs[0], store, 60, 8, seed=1, say=said.append)
    pretrain_trunk(runs[1], store, 60, 8, seed=1, say=lambda _: None)
    pretrain_trunk(runs[2], store, 60, 8, seed=2, say=lambda _: None)
    first, last = (float(x) for x in said[0].split("MSE ")[1].split(" (")[0].split(" -> "))
    assert last < 0.7 * first
    assert torch.equal(trunk_weights(runs[0]), trunk_weights(runs[1]))
    assert not torch.equal(trunk_weights(runs[0]), trunk_weights(runs[2]))
    assert not torch.equal(trunk_weights(runs[0]), before)
    assert not any(p.requires_grad for p in runs[0].policy.observer.backbone.parameters())


def test_a_frozen_random_trunk_is_refused_but_a_pretrained_one_is_not():
    with pytest.raises(UsageError, match="trunk_pretrain_steps > 0"):
        build_config(VITAPolicy.config_class, "cpu", {"frozen_backbone": "true"})
    build_config(VITAPolicy.config_class, "cpu", {"frozen_backbone": "true", "trunk_pretrain_steps": "5"})
    with pytest.raises(UsageError, match="trunk_pretrain_steps"):
        build_config(VITAPolicy.config_class, "cpu", {"trunk_pretrain_steps": "-1"})


def test_a_run_with_a_pretrained_frozen_trunk_trains_on_its_cache(store, tmp_path):
    path = tmp_path / "demos.zarr"
    store.save(path)
    from vita_bench.datasets.store import EpisodeStore

    saved = EpisodeStore.load(path)
    overrides = {**TINY, "frozen_backbone": "true", "trunk_pretrain_steps": "4"}
    config = build_config(VITAPolicy.config_class, "cpu", overrides)
    spec = RunSpec(task="PushT", policy="vita", variant=config.variant, obs_mode="image", preset="cpu",
                   overrides=canonical_overrides(VITAPolicy.config_class, "cpu", config), seed=0, steps=3,
                   batch_size=4, demos=DemoSpec(episodes=2))
    said = []
    train(spec, config, saved, tmp_path / "run", TrainOptions(eval_every=0), progress=False, say=said.append)
    assert any(m.startswith("privileged pretraining: 4 steps") for m in said)
    assert any("feature cache: encoded 24 frames" in m for m in said)
    untrained = runner_of(saved, frozen_backbone="true", trunk_pretrain_steps="4")
    caches = sorted((tmp_path / "demos.zarr.features").glob("*.json"))
    assert len(caches) == 1
    assert cache_identity(untrained.policy.observer, saved)["trunk"] not in caches[0].read_text()
    assert np.load(caches[0].with_suffix(".npy")).shape[0] == 24
