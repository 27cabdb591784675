"""DP: Diffusion Policy with a 1-D U-Net + FiLM, DDPM (100 train / 10 inference steps)."""

from vita_bench.policies.dp.configuration import DPConfig
from vita_bench.policies.dp.modeling import DPPolicy

__all__ = ["DPConfig", "DPPolicy"]
