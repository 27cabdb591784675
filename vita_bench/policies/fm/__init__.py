"""FM: conditional flow matching from Gaussian noise (transformer/MLP + AdaLN, U-Net + FiLM, cross-attention)."""

from vita_bench.policies.fm.configuration import FMConfig
from vita_bench.policies.fm.modeling import FMPolicy

__all__ = ["FMConfig", "FMPolicy"]
