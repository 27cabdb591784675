"""The normalization statistics a run trains with (and its checkpoint carries)."""

from __future__ import annotations

from vita_bench.datasets import action_frame
from vita_bench.datasets.store import EpisodeStore
from vita_bench.envs import get_task
from vita_bench.policies.registry import load_policy_class


def run_stats(store: EpisodeStore, run, config) -> dict:
    """``store``'s statistics, plus those of the run's relative chunks when ``config`` learns them
    (``run``: the :class:`~vita_bench.runspec.RunSpec`, whose policy class sets the chunking)."""
    stats = store.attrs["stats"]
    if not action_frame.is_relative(config):
        return stats
    task_spec, policy_class = get_task(run.task), load_policy_class(run.policy)
    action_frame.check_action_frame(config, task_spec)
    relative = action_frame.relative_action_stats(store, run.obs_mode, policy_class.horizon,
                                                  policy_class.n_action_steps, task_spec.action_reference)
    return {**stats, action_frame.RELATIVE_STATS_KEY: relative}
