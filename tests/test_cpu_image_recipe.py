"""The CPU image recipe: its pieces (conv trunk, spatial softmax, per-sample crops, camera sizes),
its identity, the choice `eval` makes without CUDA, and a tiny run on every task family."""

import dataclasses

import numpy as np
import pandas as pd
import pytest
import torch
from helpers.policy_contract import STATS

import vita_bench
from vita_bench.cli import main
from vita_bench.datasets.scripted import demo_store_path
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task, make_env
from vita_bench.errors import UsageError
from vita_bench.pipeline import plan_run
from vita_bench.policies.common.vision import SpatialSoftmax, conv_trunk, crop_rows
from vita_bench.policies.runner import build_runner
from vita_bench.recipes import identity_stats
from vita_bench.runspec import DemoSpec
from vita_bench.training.checkpoint import Checkpoint

TINY_TRUNK = ["--set", "conv_channels=8,8,8", "--set", "trunk_pretrain_steps=2"]
"""A small conv trunk, and the recipes' privileged pretraining cut to 2 steps."""
TINY_VITA = ["--set", "latent_dim=32", "--set", "flow_layers=1", "--set", "decoder_blocks=1",
             "--set", "state_hidden_dim=32", *TINY_TRUNK]
ROLLOUT = ["--episodes", "1", "--envs", "1", "--vectorization", "sync", "--quiet"]
ONE_DEMO_WORKER = ["--demo-workers", "1"]
"""Demos in this process: a worker pool would start processes and finish episodes no one needs (PushT's
cheap demos keep the default pool, so the command's worker path is run here too)."""


def test_crop_rows_crops_each_row_at_its_own_offset():
    image = torch.arange(3 * 2 * 6 * 7, dtype=torch.float32).view(3, 2, 6, 7)
    tops, lefts = torch.tensor([0, 1, 2]), torch.tensor([3, 0, 1])
    out = crop_rows(image, tops, lefts, 4, 4)
    for i in range(3):
        t, x = int(tops[i]), int(lefts[i])
        assert torch.equal(out[i], image[i, :, t : t + 4, x : x + 4])


def test_spatial_softmax_finds_the_peak():
    pool = SpatialSoftmax(1, 1)
    with torch.no_grad():
        pool.keypoints.weight.fill_(1.0)
        pool.keypoints.bias.zero_()
    fmap = torch.zeros(1, 1, 5, 9)
    fmap[0, 0, 4, 0] = 100.0  # bottom-left corner
    x, y = pool(fmap)[0].tolist()
    assert x == pytest.approx(-1.0, abs=1e-4) and y == pytest.approx(1.0, abs=1e-4)


def test_conv_trunk_halves_three_times():
    assert conv_trunk((8, 16, 16, 32))(torch.zeros(2, 3, 64, 96)).shape == (2, 32, 8, 12)


def test_training_crops_differ_per_sample_only_with_sample_offsets():
    def crops(offsets):
        runner = build_runner("vita", "PushT", "image", STATS, "cpu", {"crop_offsets": offsets})
        observer = runner.policy.observer.train()
        image = torch.rand(1, 3, 96, 96).expand(16, -1, -1, -1)
        torch.manual_seed(0)
        out = observer.crop(image)
        return [bool(torch.equal(out[0], row)) for row in out[1:]]

    assert all(crops("batch")) and not all(crops("sample"))


def test_cpu_preset_sizes_cameras_by_family():
    for task, size, crop in [("ThreadNeedle", (72, 96), (67, 92)), ("CloseBox", (64, 64), (56, 56)),
                             ("PushT", (96, 96), (84, 84)), ("Square", (84, 84), (74, 74))]:
        spec = build_runner("vita", task, "image", identity_stats(task), "cpu").spec
        assert spec.image_shape == (3, *size) and spec.crop_shape == crop, task
    paper = build_runner("vita", "ThreadNeedle", "image", identity_stats("ThreadNeedle"), None, {"latent_dim": "32"}).spec
    assert paper.image_shape == (3, 240, 320) and paper.crop_shape == (224, 308)
    sized = build_runner("vita", "ThreadNeedle", "image", identity_stats("ThreadNeedle"), "cpu", {"image_size": "48x64"}).spec
    assert sized.image_shape == (3, 48, 64) and sized.crop_shape == (45, 62)


@pytest.mark.parametrize("key, value", [("image_size", "12x12"), ("image_size", "big"), ("vision_backbone", "vgg"),
                                        ("vision_pool", "max"), ("crop_offsets", "pixel"), ("conv_channels", "0,8")])
def test_bad_vision_values_are_refused(key, value):
    with pytest.raises(UsageError, match=key):
        plan_run("PushT", "vita", "image", "cpu", {key: value})


def test_grid_variant_refuses_spatial_softmax_and_projects_a_narrow_trunk():
    with pytest.raises(UsageError, match="vision_pool=avg"):
        build_runner("vita", "PushT", "image", STATS, "cpu", {"variant": "grid"})
    runner = build_runner("vita", "PushT", "image", STATS, "cpu", {"variant": "grid", "vision_pool": "avg"})
    obs = {"state": np.zeros((2, 2), np.float32), "image": np.zeros((2, 96, 96, 3), np.uint8)}
    assert runner.policy.observer(runner.observation(obs)).shape == (2, 10, 512)


def test_act_attends_to_the_conv_feature_map():
    runner = build_runner("act", "PushT", "image", STATS, "cpu")
    obs = {"state": np.zeros((1, 2), np.float32), "image": np.zeros((1, 96, 96, 3), np.uint8)}
    runner.eval()
    assert runner.predict_actions(obs).shape == (1, runner.spec.n_action_steps, 2)
    assert runner.policy.obs_proj.in_channels == 64


def test_image_size_is_part_of_the_identity_only_when_not_the_tasks():
    native = plan_run("ThreadNeedle", "vita", "image", "cpu", {"image_size": "native"}).spec
    cpu = plan_run("ThreadNeedle", "vita", "image", "cpu").spec
    assert native.demos.image_size is None and "image_size" not in native.to_dict()["demos"]
    assert cpu.demos.image_size == (72, 96) and cpu.run_id != native.run_id
    recipe = get_task("ThreadNeedle").image_recipe
    assert (cpu.steps, cpu.batch_size) == (native.steps, native.batch_size) == (recipe.steps, recipe.batch_size)
    state = plan_run("ThreadNeedle", "vita", "state", "cpu").spec
    assert state.demos.image_size is None and state.batch_size == 128
    assert state.steps == get_task("ThreadNeedle").default_train_steps
    assert demo_store_path("data", "ThreadNeedle", cpu.demos).name == "demos-200ep-seed0-72x96.zarr"
    assert demo_store_path("data", "ThreadNeedle", native.demos).name == "demos-200ep-seed0.zarr"
    assert type(cpu).from_dict(cpu.to_dict()) == cpu
    assert plan_run("PushT", "vita", "image", "paper").spec == plan_run("PushT", "vita", "image", None).spec


def test_a_store_of_another_size_is_refused(tmp_path):
    frames = {"agent_pos": np.zeros((4, 21), np.float32), "environment_state": np.zeros((4, 14), np.float32),
              "action": np.zeros((4, 21), np.float32), "img": np.zeros((4, 240, 320, 3), np.uint8)}
    store = EpisodeStore.from_episodes([frames], attrs={"task": "ThreadNeedle"})
    store.check_fits(get_task("ThreadNeedle"), True)
    with pytest.raises(UsageError, match="240x320 images; this run of task ThreadNeedle needs 72x96"):
        store.check_fits(get_task("ThreadNeedle"), True, image_size=(72, 96))


@pytest.mark.parametrize("task, policy", [("PushT", "vita"), ("ThreadNeedle", "vita"), ("Can", "vita"),
                                          ("CloseBox", "vita"), ("CloseBox", "dp")])
def test_cpu_image_preset_trains_and_evaluates_each_family(tmp_path, monkeypatch, capsys, task, policy):
    monkeypatch.chdir(tmp_path)
    tiny = TINY_VITA if policy == "vita" else ["--set", "down_dims=16,32", "--set", "num_inference_steps=4", *TINY_TRUNK]
    workers = [] if task == "PushT" else ONE_DEMO_WORKER
    assert main(["eval", "--policy", policy, "--task", task, "--preset", "cpu", "--steps", "2", "--batch-size", "4",
                 "--demo-episodes", "1", *tiny, *workers, *ROLLOUT]) == 0
    row = pd.read_csv(tmp_path / "results" / "results.csv").iloc[0]
    assert row.preset == "cpu" and row.obs_mode == "image" and row.episodes == 1 and row.checkpoint_step == 2
    spec = get_task(task)
    size = spec.camera_size("cpu")
    store = demo_store_path("data", task, DemoSpec(episodes=1, images=True,
                                                   image_size=None if size == spec.image_size else size))
    assert EpisodeStore.load(store).data["img"].shape[1:3] == size
    (last,) = (tmp_path / "runs" / task).glob("*/last.pt")
    assert Checkpoint.load(last).build_runner().spec.image_shape == (3, *size)
    # the public load API makes the env the policy was trained to see, and refuses another size
    policy = vita_bench.load_policy(last)
    env = make_env(task, **policy.env_kwargs)
    obs, _ = env.reset(seed=0)
    assert policy.predict(obs)[0].shape == (spec.action_dim,)
    env.close()
    wrong = {**obs, "pixels": {spec.camera: np.zeros((size[0] + 8, size[1], 3), np.uint8)}}
    with pytest.raises(UsageError, match="the policy sees {}x{} images".format(*size)):
        policy.reset()
        policy.predict(wrong)


def test_eval_without_cuda_picks_the_cpu_image_recipe_and_says_why(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    flags = ["eval", "--policy", "vita", "--task", "CloseBox", "--steps", "1", "--batch-size", "2",
             "--demo-episodes", "1", *TINY_VITA, *ONE_DEMO_WORKER, *ROLLOUT]
    assert main(flags) == 0
    out = capsys.readouterr().out
    assert "no CUDA here: the paper's image recipe (vita on CloseBox, 128x128 images, resnet18, batch 2, 1 steps)" in out
    assert ("Using the CPU image recipe instead (--preset cpu: 64x64 images, conv trunk pretrained to regress "
            "environment_state (2 steps), frozen, batch 2, 1 steps)") in out
    row = pd.read_csv(tmp_path / "results" / "results.csv").iloc[0]
    assert row.preset == "cpu"
    # `--preset paper` keeps the paper's recipe, and still says what it costs here
    assert main([*flags, "--preset", "paper"]) == 0
    out = capsys.readouterr().out
    assert "no CUDA here: the paper's image recipe" in out and "`--preset cpu` is the CPU image recipe" in out
    assert list(pd.read_csv(tmp_path / "results" / "results.csv").preset) == ["cpu", "paper"]
    # a run that is already trained is used as named, with no estimate
    assert main([*flags, "--preset", "paper"]) == 0
    assert "no CUDA" not in capsys.readouterr().out


def test_state_runs_keep_their_identity():
    """State runs are unchanged by the CPU image recipe: the main job's run id (README) is the one its
    recipe names, and the recipe's earlier configuration (absolute chunks) keeps the id it had."""
    run = plan_run("PushT", "vita", "state", "cpu")  # the README's main job: `eval ... --obs state --preset cpu`
    assert dataclasses.asdict(run.spec)["demos"]["image_size"] is None
    assert run.spec.run_id == "2e7ca21448"
    assert plan_run("PushT", "vita", "state", "cpu", {"action_frame": "absolute"}).spec.run_id == "a057c5a955"


def test_paper_cost_separates_the_fixed_part_of_a_step_from_the_per_row_part():
    from vita_bench.recipes import duration_text, extrapolate

    assert extrapolate((2, 1.0), (8, 2.2), 128) == pytest.approx(2.2 + 0.2 * 120)
    assert extrapolate((8, 2.0), (8, 2.0), 128) == pytest.approx(32.0)  # one batch: scaled
    assert extrapolate((2, 2.0), (8, 1.9), 128) == pytest.approx(1.9)  # noise: never below the larger batch
    assert [duration_text(s) for s in (600, 3 * 3600, 3 * 86400)] == ["10 minutes", "3 hours", "3.0 days"]
