"""The frozen trunk's feature cache: built once beside the store, reused, rebuilt when the trunk or
the store changes; a step on cached maps is the step on live frames."""

import numpy as np
import pytest
import torch
from helpers.stores import random_walk_store

from vita_bench.datasets.sampler import WindowSampler
from vita_bench.datasets.store import EpisodeStore
from vita_bench.policies.runner import build_runner
from vita_bench.training.feature_cache import cache_dir, training_features

FROZEN = {"vision_backbone": "efficientnet_lite0", "backbone_weights": "imagenet", "frozen_backbone": "true",
          "efficientnet_blocks": "3", "latent_dim": "32", "flow_layers": "1", "state_hidden_dim": "32"}


@pytest.fixture(scope="module")
def saved_store(tmp_path_factory):
    path = tmp_path_factory.mktemp("demos") / "demos.zarr"
    random_walk_store(n_episodes=2, steps=12).save(path)
    return path


def frozen_runner(store, **extra):
    torch.manual_seed(0)
    return build_runner("vita", "PushT", "image", store.attrs["stats"], "cpu", {**FROZEN, **extra})


def messages(runner, store):
    said = []
    features = training_features(runner, store, say=said.append)
    return features, said


def test_cache_is_built_once_then_reused(saved_store):
    store = EpisodeStore.load(saved_store)
    runner = frozen_runner(store)
    first, said = messages(runner, store)
    assert "encoded 24 frames" in said[0]
    files = sorted(cache_dir(saved_store).glob("*.npy"))
    assert len(files) == 1 and files[0].with_suffix(".json").is_file()
    stamp = files[0].stat().st_mtime_ns
    again, said = messages(frozen_runner(store), store)
    assert "reusing" in said[0]
    assert files[0].stat().st_mtime_ns == stamp
    np.testing.assert_array_equal(first, again)
    assert first.shape == (24, 24, 24, 24)  # 3 blocks: 24 channels at stride 4 of 96x96


def test_another_trunk_or_another_store_gets_its_own_cache(saved_store, tmp_path):
    store = EpisodeStore.load(saved_store)
    base, _ = messages(frozen_runner(store), store)
    deeper, said = messages(frozen_runner(store, efficientnet_blocks="4"), store)
    assert "encoded" in said[0] and deeper.shape[1] == 40
    runner = frozen_runner(store)
    with torch.no_grad():
        runner.policy.observer.backbone._conv_stem.weight[0, 0, 0, 0] += 1.0
    changed, said = messages(runner, store)
    assert "encoded" in said[0] and not np.array_equal(changed, base)

    store.data["img"][5] = 255 - store.data["img"][5]  # the same fingerprint (low-dim arrays), other frames
    store.save(tmp_path / "other.zarr")
    other = EpisodeStore.load(tmp_path / "other.zarr")
    assert other.fingerprint() == store.fingerprint()
    _, said = messages(frozen_runner(other), other)
    assert "encoded" in said[0]
    assert len(list(cache_dir(saved_store).glob("*.npy"))) == 3


def test_store_in_memory_is_encoded_without_a_file():
    store = random_walk_store(n_episodes=1, steps=6)
    features, said = messages(frozen_runner(store), store)
    assert features.shape[0] == 6 and said == []


def test_unfrozen_or_state_runs_use_no_cache(saved_store):
    store = EpisodeStore.load(saved_store)
    assert training_features(frozen_runner(store, frozen_backbone="false"), store) is None
    state = build_runner("vita", "PushT", "state", store.attrs["stats"], "cpu")
    assert training_features(state, store) is None


@pytest.mark.parametrize("offsets", ["sample", "batch"])
def test_a_cached_step_is_the_live_step(saved_store, offsets):
    store = EpisodeStore.load(saved_store)
    runner = frozen_runner(store, crop_offsets=offsets)
    features = training_features(runner, store, say=lambda _: None)
    horizon, n_act = runner.spec.horizon, runner.spec.n_action_steps
    live = WindowSampler(store, "image", horizon, n_act).batch_at(0, 8, seed=3)
    cached = WindowSampler(store, "image", horizon, n_act, features=features).batch_at(0, 8, seed=3)
    assert "image" not in cached and "features" not in live
    runner.train()
    losses = []
    for rows in (live, cached):
        torch.manual_seed(7)
        loss, _ = runner.policy.compute_loss(runner.training_batch(rows))
        loss.backward()
        losses.append((float(loss.detach()), runner.policy.vision_head.weight.grad.clone()))
        runner.zero_grad()
    assert losses[0][0] == pytest.approx(losses[1][0], rel=1e-5)
    torch.testing.assert_close(losses[0][1], losses[1][1], rtol=1e-4, atol=1e-6)


def test_evaluation_encodes_live_frames_with_the_cropped_share(saved_store):
    store = EpisodeStore.load(saved_store)
    runner = frozen_runner(store, eval_crop="center").eval()
    obs = {"state": store.data["agent_pos"][:2], "image": store.data["img"][:2]}
    chunk = runner.predict_actions(obs)
    assert chunk.shape == (2, runner.spec.n_action_steps, runner.spec.action_dim) and np.isfinite(chunk).all()
    fmap = runner.policy.observer.feature_map(runner.observation(obs))
    assert fmap.shape[-2:] == (21, 21)  # 84/96 of the 24x24 map


def test_cpu_pretrained_and_privileged_presets_are_the_cpu_one_with_another_trunk():
    from vita_bench.policies.config import build_config
    from vita_bench.policies.registry import load_policy_class

    for name in ("vita", "fm", "dp", "act"):
        config_class = load_policy_class(name).config_class
        pretrained, cpu = build_config(config_class, "cpu-pretrained"), build_config(config_class, "cpu")
        assert (pretrained.vision_backbone, pretrained.backbone_weights, pretrained.frozen_backbone) == (
            "efficientnet_lite0", "imagenet", True)
        assert pretrained.image_size == cpu.image_size == "cpu" and pretrained.lr == cpu.lr
        privileged = build_config(config_class, "cpu-privileged")
        assert (privileged.vision_backbone, privileged.trunk_pretrain_steps, privileged.frozen_backbone) == (
            cpu.vision_backbone, 1000, True)


def test_cpu_trunk_presets_take_the_cpu_image_budget():
    from vita_bench.envs import get_task
    from vita_bench.pipeline import plan_run

    cpu = plan_run("CloseBox", "vita", "image", preset="cpu")
    for preset in ("cpu-pretrained", "cpu-privileged"):
        other = plan_run("CloseBox", "vita", "image", preset=preset)
        assert other.spec.steps == cpu.spec.steps == get_task("CloseBox").image_recipe.steps
        assert other.spec.batch_size == cpu.spec.batch_size
        assert other.spec.demos == cpu.spec.demos and other.spec.name != cpu.spec.name
