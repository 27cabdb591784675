"""vita-bench: a Gymnasium benchmark suite for visuomotor imitation-learning policies."""

from vita_bench import envs, wrappers  # noqa: F401  (importing envs registers the tasks)
from vita_bench.version import __version__  # noqa: F401


def __getattr__(name: str):
    # ``vita_bench.load_policy`` needs torch; importing the package (and so the command line's
    # ``--help`` and ``tasks``) does not, so it is imported on first use.
    if name == "load_policy":
        from vita_bench.predictor import load_policy

        return load_policy
    raise AttributeError(f"module 'vita_bench' has no attribute {name!r}")


__all__ = ["__version__", "envs", "load_policy", "wrappers"]
