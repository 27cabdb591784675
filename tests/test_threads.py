"""The CPU thread rule: half the CPUs for training and rollouts, unless OMP_NUM_THREADS says."""

import torch

from vita_bench import threads


def test_work_threads_follow_the_machine_and_the_user(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    for cpus, expected in ((16, 8), (2, 1), (1, 1)):
        monkeypatch.setattr(threads, "usable_cpus", lambda cpus=cpus: cpus)
        assert threads.work_threads() == expected
    monkeypatch.setattr(threads.os, "getloadavg", lambda: (9.0, 0.0, 0.0))  # the load does not matter
    assert threads.work_threads() == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert threads.work_threads() == 2


def test_intra_op_threads_are_restored():
    before = torch.get_num_threads()
    with threads.intra_op_threads(torch.device("cpu"), 1) as n:
        assert n == 1 and torch.get_num_threads() == 1
    assert torch.get_num_threads() == before
    with threads.intra_op_threads(torch.device("cuda"), 1) as n:  # only the CPU is changed
        assert n is None and torch.get_num_threads() == before
