"""How many intra-op CPU threads torch uses for each kind of work (the rule the README states).

torch's default (one thread per core) oversubscribes a busy machine: every operator ends in a
barrier that waits for the slowest thread, and a thread that lost its core to another process
holds up all of them. On a 2-core Xeon with other jobs running (load average 6-9), a training step
of VITA's ``cpu`` preset on image PushT at batch 32 took 4.6-5.0 s with one thread and 10.3-16.0 s
with two. So:

- latency at batch 1: one thread (:func:`vita_bench.evaluation.efficiency.latency_threads`);
- training, and policy inference during rollouts: half the CPUs this process may run on (at least
  1), leaving the rest to the environment and demo worker processes that run beside it. The count
  depends on the machine only, never on its load at the moment: a different thread count can round
  a reduction differently, and a run resumed on the same machine must be the run it would have been.
  The training processes of one data-parallel run share that half (``vita-bench train --nproc N``
  sets ``OMP_NUM_THREADS`` to it for its ranks);
- ``OMP_NUM_THREADS``, when set, is the user's choice and wins over the second rule.
"""

from __future__ import annotations

import contextlib
import os

import torch


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def work_threads(processes: int = 1) -> int:
    """Intra-op threads for training and rollout inference (see the module docstring), per process
    when ``processes`` training processes share this machine."""
    user = os.environ.get("OMP_NUM_THREADS", "")
    if user.isdigit() and int(user) > 0:
        return int(user)
    return max(1, usable_cpus() // 2 // processes)


@contextlib.contextmanager
def intra_op_threads(device: torch.device, count: int):
    """``count`` torch intra-op threads for the block on the CPU (other devices: unchanged);
    yields the count, or ``None`` off the CPU."""
    if device.type != "cpu":
        yield None
        return
    previous = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield count
    finally:
        torch.set_num_threads(previous)


def compute_threads(device: torch.device):
    """:func:`work_threads` intra-op threads for the block (training, rollouts)."""
    return intra_op_threads(device, work_threads())
