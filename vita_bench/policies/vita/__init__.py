"""VITA: vision-to-action flow matching (the paper's policy)."""

from vita_bench.policies.vita.configuration import VITAConfig
from vita_bench.policies.vita.modeling import VITAPolicy

__all__ = ["VITAConfig", "VITAPolicy"]
