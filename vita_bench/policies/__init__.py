"""Policies: the interface, shared building blocks, and the built-in vita / fm / dp / act."""

from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.config import PolicyConfig

__all__ = ["Policy", "PolicyConfig", "PolicySpec"]
