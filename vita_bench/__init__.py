"""vita-bench: a Gymnasium benchmark suite for visuomotor imitation-learning policies."""

from vita_bench import envs, wrappers  # noqa: F401  (importing envs registers the tasks)
from vita_bench.predictor import load_policy  # noqa: F401
from vita_bench.version import __version__  # noqa: F401
