"""Data-parallel training with ``torch.distributed``: the process group, per-rank seeds, the DDP wrapper.

A run trains in ``world`` processes (ranks) when launched by ``torchrun`` (or ``vita-bench train
--nproc N``, which re-executes itself under it): the launcher sets ``RANK``, ``WORLD_SIZE`` and
``LOCAL_RANK``. Each rank trains on its rows of the global batch (``--batch-size`` stays the global
batch, part of the run's identity); DistributedDataParallel averages the gradients, so every rank
takes the same optimizer step. NCCL joins the ranks on CUDA devices, gloo on CPUs.

Only rank 0 takes the run directory's lock, writes checkpoints, logs and ``config.json``, prints
and runs periodic evaluations; the others wait for it at the next collective, so the process
group's timeout is generous (:data:`TIMEOUT`).

Each rank seeds torch's generator (and numpy's, Python's) from ``(seed, rank)`` after the model is
built, so the ranks draw different flow times and diffusion noise; rank 0 keeps the single-process
stream. A 2-process run is therefore not bitwise a 1-process run of the same global batch, only
equal in expectation (and equal up to float rounding for a loss that draws no noise). Loss terms
that couple the rows of a batch (VITA's minibatch OT pairing and InfoNCE) see each rank's rows.
"""

from __future__ import annotations

import atexit
import datetime
import os
import random
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import torch
import torch.distributed as dist
from torch import nn

from vita_bench.errors import UsageError
from vita_bench.threads import work_threads

TIMEOUT = datetime.timedelta(hours=2)
"""How long a rank waits at a collective: covers rank 0's periodic evaluations and checkpoint saves."""


@dataclass(frozen=True)
class World:
    """This process's place among the ranks of one training run (``size`` 1: a single process)."""

    rank: int = 0
    size: int = 1
    local_rank: int = 0

    @classmethod
    def from_env(cls) -> World:
        """The ranks ``torchrun`` describes in ``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` (unset: one)."""
        try:
            size = int(os.environ.get("WORLD_SIZE", "1"))
            rank = int(os.environ.get("RANK", "0"))
            local_rank = int(os.environ.get("LOCAL_RANK", str(rank)))
        except ValueError as exc:
            raise UsageError(f"RANK, WORLD_SIZE and LOCAL_RANK must be whole numbers ({exc})") from exc
        if size < 1 or not 0 <= rank < size:
            raise UsageError(f"RANK {rank} is not a rank of WORLD_SIZE {size}")
        return cls(rank, size, local_rank)

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.size > 1

    def barrier(self) -> None:
        if self.distributed:
            dist.barrier()

    def mean(self, values: list[float], device: torch.device) -> list[float]:
        """The mean over the ranks of each value (every rank calls it with as many values)."""
        if not self.distributed:
            return values
        tensor = torch.tensor(values, dtype=torch.float64, device=device)
        dist.all_reduce(tensor)
        return (tensor / self.size).tolist()

    def gather(self, value) -> list:
        """Every rank's ``value`` (a picklable object), in rank order, on every rank."""
        if not self.distributed:
            return [value]
        values = [None] * self.size
        dist.all_gather_object(values, value)
        return values


def check_batch_size(batch_size: int, world: int) -> None:
    """The global batch splits into equal per-rank batches, or one error line."""
    if batch_size % world:
        valid = [n for n in range(1, batch_size + 1) if batch_size % n == 0]
        raise UsageError(f"--batch-size {batch_size} (the global batch) does not divide by {world} processes; "
                         f"give a multiple of {world} or a process count in {', '.join(map(str, valid))}")


def check_full_batches(windows: int, batch_size: int, world: int) -> None:
    """A store with fewer training windows than the global batch gives every step the whole store,
    which the ranks could not split evenly: refused in one line for ``world`` > 1."""
    if world > 1 and windows < batch_size:
        raise UsageError(f"the demo store has {windows} training windows, fewer than the global batch "
                         f"{batch_size}: {world} processes need full batches; lower --batch-size")


def join(world: World, device: torch.device) -> torch.device:
    """Join the process group of ``world`` (NCCL on CUDA, gloo otherwise) unless this process is in
    one already; returns this rank's device (``cuda:LOCAL_RANK`` on CUDA). The group lasts as long
    as the process: torch cannot start a second one on the launcher's rendezvous store, whose keys
    the first one left there."""
    if device.type == "cuda" and world.distributed:
        if world.local_rank >= torch.cuda.device_count():
            raise UsageError(f"rank {world.rank} needs CUDA device {world.local_rank}, but this machine has "
                             f"{torch.cuda.device_count()}: start at most that many processes per machine")
        device = torch.device("cuda", world.local_rank)
        torch.cuda.set_device(device)
    if not world.distributed or dist.is_initialized():
        return device
    if device.type not in ("cpu", "cuda"):
        raise UsageError(f"multi-process training runs on CUDA (NCCL) or the CPU (gloo), not on {device.type}")
    dist.init_process_group("nccl" if device.type == "cuda" else "gloo", timeout=TIMEOUT)
    atexit.register(dist.destroy_process_group)
    return device


def seed_rank(seed: int, rank: int, step: int = 0) -> None:
    """Seed rank ``rank``'s generators from ``(seed, rank, step)``; rank 0 keeps the stream the
    run's seed started (so a 1-process run is the single-process trainer's, bit for bit)."""
    if rank == 0:
        return
    derived = int(np.random.SeedSequence([seed, rank, step]).generate_state(1)[0])
    random.seed(derived)
    np.random.seed(derived)
    torch.manual_seed(derived)


class LossModule(nn.Module):
    """A policy whose ``forward`` is its ``compute_loss``: DDP reduces the gradients of what a
    forward computed, and policies compute their training loss in ``compute_loss``."""

    def __init__(self, policy: nn.Module):
        super().__init__()
        self.policy = policy

    def forward(self, batch: dict[str, torch.Tensor]):
        return self.policy.compute_loss(batch)


def data_parallel(policy: nn.Module, device: torch.device):
    """``policy.compute_loss`` with gradients averaged over the ranks (DDP; the ranks start from
    rank 0's weights and buffers)."""
    ids = [device.index] if device.type == "cuda" else None
    return nn.parallel.DistributedDataParallel(LossModule(policy), device_ids=ids)


def relaunch(nproc: int, arguments: list[str]) -> int:
    """``python -m vita_bench ARGUMENTS`` in ``nproc`` ranks on this machine under torchrun
    (``--standalone``: a rendezvous of its own); returns torchrun's exit code. The ranks share the
    training threads of the thread rule unless ``OMP_NUM_THREADS`` is set."""
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", str(nproc),
               "-m", "vita_bench", *arguments]
    env = {**os.environ, "OMP_NUM_THREADS": str(work_threads(nproc))}
    process = subprocess.Popen(command, env=env)
    try:
        return process.wait()
    except KeyboardInterrupt:  # torchrun got the same SIGINT: let it stop its ranks, then report it
        process.wait()
        raise
