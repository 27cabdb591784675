"""vita-bench: a Gymnasium benchmark suite for visuomotor imitation-learning policies."""

__version__ = "0.1.0"

from vita_bench import envs  # noqa: E402,F401  (registers the tasks)
from vita_bench import wrappers  # noqa: E402,F401
from vita_bench.predictor import load_policy  # noqa: E402,F401
