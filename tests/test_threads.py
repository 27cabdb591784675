"""The CPU thread rule: free CPUs by the load average for training and rollouts, unless OMP_NUM_THREADS says."""

import torch

from vita_bench import threads


def test_work_threads_follow_the_load_and_the_user(monkeypatch):
    monkeypatch.setattr(threads, "usable_cpus", lambda: 4)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (1.4, 0.0, 0.0))
    assert threads.work_threads() == 3
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (9.0, 0.0, 0.0))
    assert threads.work_threads() == 1  # a busy machine: one thread, never zero
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert threads.work_threads() == 2


def test_intra_op_threads_are_restored():
    before = torch.get_num_threads()
    with threads.intra_op_threads(torch.device("cpu"), 1) as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with threads.intra_op_threads(torch.device("cuda"), 1) as n:  # only the CPU is changed
        assert n is None and torch.get_num_threads() == before
