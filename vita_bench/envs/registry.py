"""The task table and its Gymnasium registration."""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium as gym

from vita_bench.envs import av_aloha, closebox, pusht, robomimic
from vita_bench.envs.expert import Expert, expert_rng
from vita_bench.envs.spec import TaskSpec
from vita_bench.errors import UsageError

TASKS: dict[str, TaskSpec] = {}
"""The registered tasks by name, in the order of :data:`TASK_TABLE`."""


def register_task(spec: TaskSpec) -> TaskSpec:
    """Add a task to the table and register ``vita_bench/<name>-v0`` with Gymnasium."""
    TASKS[spec.name] = spec
    if spec.gym_id not in gym.registry:
        gym.register(
            id=spec.gym_id,
            entry_point=spec.env_entry_point,
            max_episode_steps=spec.max_episode_steps,
            kwargs=dict(spec.env_kwargs),
        )
    return spec


def get_task(name: str) -> TaskSpec:
    """The task named ``name`` in any letter case (``threadneedle``); its ``.name`` is canonical."""
    spec = TASKS.get(name) or {key.lower(): s for key, s in TASKS.items()}.get(str(name).lower())
    if spec is None:
        raise UsageError(f"unknown task {name!r}; valid tasks: {', '.join(sorted(TASKS))}")
    return spec


def make_env(name: str, **kwargs: Any) -> gym.Env:
    """``gymnasium.make`` for a task by its short name (``PushT``)."""
    return gym.make(get_task(name).gym_id, **kwargs)


def _load(entry_point: str):
    module, _, attr = entry_point.partition(":")
    return getattr(importlib.import_module(module), attr)


def make_expert(name: str, env: gym.Env, seed: int | None = None) -> Expert:
    """The scripted expert of a task, bound to ``env`` (wrapped or not)."""
    expert_cls = _load(get_task(name).expert_entry_point)
    return expert_cls(env.unwrapped, expert_rng(seed))


TASK_TABLE: tuple[TaskSpec, ...] = (pusht.PUSHT, robomimic.CAN, robomimic.SQUARE, closebox.CLOSEBOX, *av_aloha.TASKS)
"""Every task, in the order of the task table (`vita-bench tasks`, README). The families declare their
TaskSpecs and import nothing from here: the table is plain data."""
for _spec in TASK_TABLE:
    register_task(_spec)
