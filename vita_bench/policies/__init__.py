"""Policies: the interface, shared building blocks, and the built-in vita / fm / dp / act."""

from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.config import PolicyConfig, check_choice, check_nonnegative, check_positive

__all__ = ["Policy", "PolicyConfig", "PolicySpec", "check_choice", "check_nonnegative", "check_positive"]
