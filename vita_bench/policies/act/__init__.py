"""ACT: the Action Chunking Transformer (CVAE, latent 32, KL weight 10)."""

from vita_bench.policies.act.configuration import ACTConfig
from vita_bench.policies.act.modeling import ACTPolicy

__all__ = ["ACTConfig", "ACTPolicy"]
