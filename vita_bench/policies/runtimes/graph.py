"""A policy's inference as one traced graph: ``torch.export`` of the whole chunk or of the head.

The graph's inputs are the observation (or the head's features) as a flat list of tensors followed
by the chunk's noise (:class:`~vita_bench.policies.noise.Draw`), so nothing random is baked into
it: the caller draws that noise from the episode streams exactly as the eager policy would
(:func:`vita_bench.policies.noise.draw`) and the graph computes the same function. The batch
dimension is symbolic (traced at batch 2: torch.export specializes a size of 1). Python control
flow is unrolled at trace time, which suits the built-ins: VITA's and FM's fixed Euler grids, DP's
fixed DDPM step grid, ACT's single pass.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn
from torch.utils._pytree import TreeSpec, tree_flatten, tree_unflatten

from vita_bench.errors import PluginError
from vita_bench.policies import noise

PARTS = ("whole", "head")
"""``whole``: observation -> chunk (``predict_chunk``); ``head``: features -> chunk (``predict_from_features``)."""
TRACE_BATCH = 2


class ExportError(PluginError):
    """A policy's inference cannot become a graph (the message names the policy, the part and why)."""


class GraphInputs(nn.Module):
    """``policy``'s ``part`` as a function of flat tensors: the input leaves, then the noise tensors."""

    def __init__(self, policy: nn.Module, part: str, spec: TreeSpec, n_leaves: int):
        super().__init__()
        self.policy, self.part, self.spec, self.n_leaves = policy, part, spec, n_leaves

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        inputs = tree_unflatten(list(tensors[: self.n_leaves]), self.spec)
        with noise.supplied(tensors[self.n_leaves :]):
            if self.part == "whole":
                return self.policy.predict_chunk(inputs)
            return self.policy.predict_from_features(inputs)


@dataclass
class TracedPart:
    """What running one part of a policy as a graph needs besides the graph itself."""

    part: str
    draws: list[noise.Draw]
    spec: TreeSpec
    n_leaves: int

    def flat_inputs(self, inputs, batch_size: int, device: torch.device) -> list[torch.Tensor]:
        """The graph's inputs for ``inputs`` (an observation or features): leaves, then fresh noise."""
        leaves, _ = tree_flatten(inputs)
        return [*leaves, *noise.draw(self.draws, batch_size, device)]


def eager_call(policy: nn.Module, part: str, inputs):
    return policy.predict_chunk(inputs) if part == "whole" else policy.predict_from_features(inputs)


def repeat_rows(inputs, batch_size: int):
    """A batch of ``batch_size`` rows from a batch of one (every leaf's first row repeated)."""
    leaves, spec = tree_flatten(inputs)
    return tree_unflatten([t[:1].expand(batch_size, *t.shape[1:]).contiguous() for t in leaves], spec)


@torch.no_grad()
def trace_part(policy: nn.Module, part: str, sample) -> tuple[torch.export.ExportedProgram, TracedPart]:
    """``policy``'s ``part`` exported for inputs shaped like ``sample`` (a batch-1 observation or
    features), with a symbolic batch dimension; raises :class:`PluginError` naming why it cannot be."""
    name = getattr(policy, "name", type(policy).__name__)
    policy.eval()
    sample = repeat_rows(sample, TRACE_BATCH)
    try:
        with noise.recording() as draws:
            eager_call(policy, part, sample)
        leaves, spec = tree_flatten(sample)
        info = TracedPart(part, list(draws), spec, len(leaves))
        with noise.recording():  # example noise from the global generator, not from an episode's stream
            args = tuple(info.flat_inputs(sample, TRACE_BATCH, leaves[0].device))
        batch = torch.export.Dim("batch", min=1, max=4096)
        dynamic = tuple({0: batch} for _ in args)
        program = torch.export.export(GraphInputs(policy, part, spec, len(leaves)), args, dynamic_shapes=(dynamic,),
                                      strict=False)
    except Exception as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise ExportError(f"policy {name!r} cannot be traced as one graph ({part}): {type(exc).__name__}: "
                          f"{reason[:300]}; use --runtime eager") from exc
    return program, info
