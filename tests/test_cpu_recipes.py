"""The CPU recipes: `--preset cpu` trains the task's `cpu_state_recipe` (state) or `cpu_image_recipe`
(images): steps, batch, demos and config settings, unless a flag says otherwise; nothing else changes."""

from __future__ import annotations

import dataclasses

import pytest

from vita_bench.envs import TASKS, get_task
from vita_bench.envs.spec import CPU_IMAGE_BATCH_SIZE, PRIVILEGED_TRUNK, CpuRecipe
from vita_bench.pipeline import plan_run
from vita_bench.policies.config import build_config
from vita_bench.policies.registry import load_policy_class

BUDGET = CpuRecipe(steps=1234, batch_size=32, demos=77, settings=(("fld_weight", "2.0"),))
IMAGE_BUDGET = CpuRecipe(steps=321, batch_size=16, demos=9,
                         settings=(("trunk_pretrain_steps", "5"), ("frozen_backbone", "true")))
POLICIES = ("vita", "fm", "dp", "act")


@pytest.fixture
def pusht_budget(monkeypatch):
    """PushT with known budgets (the registered ones are the measured recipes', which may change)."""
    from vita_bench.envs import registry

    task = dataclasses.replace(get_task("PushT"), cpu_state_recipe=BUDGET, cpu_image_recipe=IMAGE_BUDGET)
    monkeypatch.setitem(registry.TASKS, "PushT", task)
    return task


def test_cpu_state_runs_train_the_tasks_budget(pusht_budget):
    spec = plan_run("PushT", "vita", "state", "cpu").spec
    assert (spec.steps, spec.batch_size, spec.demos.episodes) == (1234, 32, 77)


def test_flags_win_over_the_budget(pusht_budget):
    spec = plan_run("PushT", "vita", "state", "cpu", steps=5, batch_size=8, demo_episodes=3).spec
    assert (spec.steps, spec.batch_size, spec.demos.episodes) == (5, 8, 3)


def test_the_budget_is_only_the_cpu_state_recipes(pusht_budget):
    paper = plan_run("PushT", "vita", "state").spec
    assert (paper.steps, paper.batch_size, paper.demos.episodes) == (pusht_budget.default_train_steps, 128,
                                                                     pusht_budget.paper_demos)
    image = plan_run("PushT", "vita", "image", "cpu")
    assert (image.spec.steps, image.spec.batch_size, image.spec.demos.episodes) == (321, 16, 9)
    assert image.config.fld_weight != 2.0 and image.config.trunk_pretrain_steps == 5


def test_registered_pusht_budget_names_the_main_job():
    budget = get_task("PushT").cpu_state_recipe
    spec = plan_run("PushT", "vita", "state", "cpu").spec
    assert budget is not None and (spec.steps, spec.batch_size, spec.demos.episodes) == (
        budget.steps, budget.batch_size, budget.demos)


def test_the_recipes_settings_join_the_config_and_the_run_identity(pusht_budget):
    run = plan_run("PushT", "vita", "state", "cpu")
    assert run.config.fld_weight == 2.0 and run.spec.overrides == (("fld_weight", "2.0"),)
    own = plan_run("PushT", "vita", "state", "cpu", {"fld_weight": "0.5"})  # the user's --set wins
    assert own.config.fld_weight == 0.5 and own.spec.overrides == ()
    assert own.spec.run_id == plan_run("PushT", "vita", "state", "cpu", {"fld_weight": "0.5"}).spec.run_id != run.spec.run_id


def test_the_recipes_settings_skip_policies_without_the_field_and_images(pusht_budget):
    assert plan_run("PushT", "dp", "state", "cpu").spec.overrides == ()  # DP has no fld_weight
    assert plan_run("PushT", "vita", "image", "cpu").config.fld_weight == 0.5
    assert plan_run("PushT", "vita", "state").config.fld_weight == 0.5


def test_the_image_recipes_settings_join_the_identity_under_cpu_only(pusht_budget):
    run = plan_run("PushT", "vita", "image", "cpu")
    assert run.config.frozen_backbone and run.spec.overrides == (("frozen_backbone", "true"),
                                                                 ("trunk_pretrain_steps", "5"))
    scratch = plan_run("PushT", "vita", "image", "cpu", {"trunk_pretrain_steps": "0", "frozen_backbone": "false"})
    assert scratch.spec.overrides == () and scratch.spec.run_id != run.spec.run_id  # the conv trunk, as before
    for preset in ("cpu-pretrained", "cpu-privileged"):  # the recipe's budget, their own trunk
        other = plan_run("PushT", "vita", "image", preset)
        assert (other.spec.steps, other.spec.batch_size, other.spec.demos.episodes) == (321, 16, 9)
        assert other.spec.overrides == () and other.config.trunk_pretrain_steps != 5


def test_a_task_without_an_image_recipe_takes_the_privileged_trunk_at_its_default_budget(monkeypatch):
    from vita_bench.envs import registry

    task = dataclasses.replace(get_task("CloseBox"), cpu_image_recipe=None)
    monkeypatch.setitem(registry.TASKS, "CloseBox", task)
    run = plan_run("CloseBox", "vita", "image", "cpu")
    assert (run.spec.steps, run.spec.batch_size, run.spec.demos.episodes) == (
        task.default_train_steps, CPU_IMAGE_BATCH_SIZE, task.paper_demos)
    assert dict(run.spec.overrides) == dict(PRIVILEGED_TRUNK)


def test_the_privileged_trunk_settings_are_the_cpu_privileged_presets():
    for name in POLICIES:
        config_class = load_policy_class(name).config_class
        assert build_config(config_class, "cpu", dict(PRIVILEGED_TRUNK)) == build_config(config_class, "cpu-privileged")


@pytest.mark.parametrize("task", sorted(TASKS))
def test_every_registered_recipe_plans_for_every_policy(task):
    """Each task's measured recipes are valid configs of the four policies (the relative frame
    included, which a task without proprio targets would refuse)."""
    spec = get_task(task)
    for policy in POLICIES:
        for obs, recipe in (("image", spec.image_recipe), ("state", spec.state_recipe)):
            run = plan_run(task, policy, obs, "cpu")
            assert (run.spec.steps, run.spec.batch_size) == (recipe.steps, recipe.batch_size)
            assert run.spec.demos.episodes == (recipe.demos or spec.paper_demos)


# The commands of the runs each family's image recipe was chosen from (docs/results/2026-12-17-image-pretrained.md
# and 2026-12-17-relative-chunks.md): preset, --set, --steps, --batch-size, --demo-episodes.
MEASURED_IMAGE_RUNS = {
    "PushT": ("cpu-privileged", {"action_frame": "relative"}, 24000, 128, 1000),  # 42% (84/200)
    "ThreadNeedle": ("cpu-privileged", {"action_frame": "relative", "trunk_pretrain_steps": "3000"}, 16000, 128, None),
    "Square": ("cpu-privileged", {}, 12000, 128, None),  # 46.5% (93/200)
    "CloseBox": ("cpu", {"trunk_pretrain_steps": "1000", "frozen_backbone": "true"}, 4000, 64, None),  # 100%
}


@pytest.mark.parametrize("task", sorted(MEASURED_IMAGE_RUNS))
def test_each_image_recipe_trains_the_configuration_it_was_measured_with(task):
    preset, sets, steps, batch, demos = MEASURED_IMAGE_RUNS[task]
    measured = plan_run(task, "vita", "image", preset, sets, steps=steps, batch_size=batch, demo_episodes=demos)
    recipe = plan_run(task, "vita", "image", "cpu")
    assert recipe.config == measured.config
    assert (recipe.spec.steps, recipe.spec.batch_size, recipe.spec.demos) == (
        measured.spec.steps, measured.spec.batch_size, measured.spec.demos)


def test_the_closebox_recipe_is_the_measured_run_itself():
    """Its settings are the --set of the measured command, so the recipe names the same run."""
    assert plan_run("CloseBox", "vita", "image", "cpu").spec.run_id == "b04470b31d"
