"""Lazy, quiet access to robosuite.

robosuite is imported only when a Robomimic environment is built, so that ``import vita_bench``
stays fast. Its console logger prints a dozen warnings on import and on every environment build
(missing private macro file, missing ``robosuite_models``, controller parts the Panda lacks, ...);
they say nothing about vita-bench's use of robosuite, so records below ERROR from robosuite's
logger are dropped. Set ``VITA_BENCH_ROBOSUITE_LOGS=1`` to see them.
"""

from __future__ import annotations

import logging
import os
import warnings
from types import ModuleType

_LOGGER_NAME = "robosuite_logs"
_robosuite: ModuleType | None = None


class _DropBelowError(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return record.levelno >= logging.ERROR


def _quiet_logger() -> None:
    if os.environ.get("VITA_BENCH_ROBOSUITE_LOGS"):
        return
    logger = logging.getLogger(_LOGGER_NAME)
    if not any(isinstance(f, _DropBelowError) for f in logger.filters):
        logger.addFilter(_DropBelowError())


def import_robosuite() -> ModuleType:
    """``import robosuite`` with its log spam filtered; raises a clear error if it is missing."""
    global _robosuite
    if _robosuite is not None:
        return _robosuite
    _quiet_logger()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import robosuite
            import robosuite.controllers  # noqa: F401
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ImportError(
            "the Robomimic tasks (Square, Can) need robosuite: "
            "pip install 'robosuite==1.5.2' 'mujoco>=3.3,<3.10'"
        ) from exc
    _robosuite = robosuite
    return robosuite
