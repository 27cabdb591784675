"""Gymnasium environments of vita-bench; importing this package registers every task.

``gymnasium.make("vita_bench/PushT-v0")`` works after ``import vita_bench``.
"""

from __future__ import annotations

from vita_bench.envs.registry import TASKS, get_task, make_env, make_expert, register_task
from vita_bench.envs.spec import TaskSpec

__all__ = ["TASKS", "TaskSpec", "get_task", "make_env", "make_expert", "register_task"]
