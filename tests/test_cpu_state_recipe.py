"""The CPU state recipe: `--preset cpu` with state observations trains the task's `cpu_state_recipe`
(steps, batch, demos, config settings) unless a flag says otherwise; nothing else changes."""

from __future__ import annotations

import dataclasses

import pytest

from vita_bench.envs import get_task
from vita_bench.envs.spec import StateRecipe
from vita_bench.pipeline import plan_run

BUDGET = StateRecipe(steps=1234, batch_size=32, demos=77, settings=(("fld_weight", "2.0"),))


@pytest.fixture
def pusht_budget(monkeypatch):
    """PushT with a known budget (the registered one is the measured recipe's, which may change)."""
    from vita_bench.envs import registry

    task = dataclasses.replace(get_task("PushT"), cpu_state_recipe=BUDGET)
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
    image = plan_run("PushT", "vita", "image", "cpu").spec
    assert (image.steps, image.batch_size, image.demos.episodes) == (pusht_budget.cpu_image_steps, 64,
                                                                     pusht_budget.paper_demos)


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
