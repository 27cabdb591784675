"""Evaluation: the Wilson interval, CPU peak memory, latency and parameter counts, seeded rollouts
and the progress bar."""

import numpy as np
import pytest
import torch

from vita_bench.evaluation.efficiency import count_parameters, measure_latency, peak_memory_bytes
from vita_bench.evaluation.rollout import run_episodes
from vita_bench.stats import wilson_interval


def test_wilson_interval_known_values():
    low, high = wilson_interval(44, 50)  # 88%
    assert low == pytest.approx(0.7619, abs=1e-3) and high == pytest.approx(0.9438, abs=1e-3)
    assert wilson_interval(0, 50)[0] == 0.0 and wilson_interval(50, 50)[1] == pytest.approx(1.0)


def test_cpu_peak_memory_counts_new_tensors_only():
    net = torch.nn.Sequential(torch.nn.Linear(64, 256), torch.nn.GELU(), torch.nn.Linear(256, 64))
    x = torch.randn(8, 64)
    with torch.no_grad():
        peak = peak_memory_bytes(lambda: net(x), torch.device("cpu"))
    # Linear output and GELU output (8 x 256 floats each) are alive together; weights don't count.
    assert peak == 2 * 8 * 256 * 4


def test_latency_and_parameter_count():
    net = torch.nn.Linear(4, 4)
    lat = measure_latency(lambda: net(torch.zeros(1, 4)), torch.device("cpu"), warmup=2, calls=10)
    assert 0 < lat.median_ms <= lat.p90_ms and lat.calls == 10
    assert count_parameters([net, net]) == 20


def follow_agent(obs, generators):
    """A trivial controller: hold still at the current position (B, 8, 2)."""
    pos = obs["state"][:, :2]
    return np.repeat(pos[:, None, :], 8, axis=1)


@pytest.mark.parametrize("vectorization", ["sync", "async"])
def test_rollouts_are_seeded_and_independent_of_worker_count(vectorization):
    a = run_episodes(follow_agent, "PushT", "state", 3, seed=7, num_envs=2, vectorization=vectorization,
                     progress=False)
    b = run_episodes(follow_agent, "PushT", "state", 3, seed=7, num_envs=3, vectorization="sync", progress=False)
    assert a.seeds == [7, 8, 9] and a.n == 3
    assert a.metrics["coverage"] == b.metrics["coverage"]
    assert a.lengths == [300, 300, 300]


def test_progress_bar_counts_finished_episodes(monkeypatch):
    """Every redraw of the eval bar shows successes over the episodes finished so far."""
    import io
    import re

    from tqdm import tqdm

    from vita_bench.evaluation import rollout

    screen = io.StringIO()
    monkeypatch.setattr(rollout, "progress_bar", lambda **kw: tqdm(**kw, file=screen, mininterval=0, miniters=1))
    run_episodes(follow_agent, "PushT", "state", 3, seed=7, num_envs=2, vectorization="sync", progress=True)
    draws = [(int(n), int(wins), int(of)) for n, wins, of in
             re.findall(r"(\d+)/3 \[[^\]]*success=(\d+)/(\d+)\]", screen.getvalue())]
    assert [n for n, _, _ in draws][-1] == 3 and {n for n, _, _ in draws} == {1, 2, 3}
    assert all(of == n and wins <= n for n, wins, of in draws), draws
