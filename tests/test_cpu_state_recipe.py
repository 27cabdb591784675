"""The CPU state recipe's budget: `--preset cpu` with state observations trains the task's
`cpu_state_budget` (steps, batch, demos) unless a flag says otherwise; nothing else changes."""

from __future__ import annotations

import dataclasses

import pytest

from vita_bench.envs import get_task
from vita_bench.envs.spec import StateBudget
from vita_bench.pipeline import plan_run

BUDGET = StateBudget(steps=1234, batch_size=32, demos=77)


@pytest.fixture
def pusht_budget(monkeypatch):
    """PushT with a known budget (the registered one is the measured recipe's, which may change)."""
    from vita_bench.envs import registry

    task = dataclasses.replace(get_task("PushT"), cpu_state_budget=BUDGET)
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
    budget = get_task("PushT").cpu_state_budget
    spec = plan_run("PushT", "vita", "state", "cpu").spec
    assert budget is not None and (spec.steps, spec.batch_size, spec.demos.episodes) == (
        budget.steps, budget.batch_size, budget.demos)
