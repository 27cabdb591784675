"""Checks the importers (robomimic, LeRobot) share: an imported array is refused in one line naming
the file and the key, before anything is written, and the store they build passes the store's own
validator (:meth:`~vita_bench.datasets.store.EpisodeStore.validate`) before they report success.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import numpy as np

from vita_bench.datasets.normalization import compute_stats
from vita_bench.datasets.store import LOWDIM_KEYS, EpisodeStore
from vita_bench.errors import UsageError

READ_ERRORS = (OSError, ValueError, TypeError, KeyError, IndexError, AttributeError, RuntimeError,
               OverflowError, MemoryError, UnicodeError)
"""What h5py, pyarrow and PyAV raise for a malformed file (their own error types derive from these)."""


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200] or type(exc).__name__


@contextlib.contextmanager
def malformed(where: str, errors: tuple[type[BaseException], ...] = READ_ERRORS) -> Iterator[None]:
    """Turn a reader's exception about ``where`` into one :class:`UsageError` line naming it."""
    try:
        yield
    except UsageError:
        raise
    except errors as exc:
        raise UsageError(f"{where} is malformed ({type(exc).__name__}: {one_line(exc)})") from exc


def numeric(where: str, value) -> np.ndarray:
    """``value`` as a real-valued array (booleans and integers included), or one line naming ``where``."""
    value = np.asarray(value)
    if value.dtype == bool:
        return value
    if not np.issubdtype(value.dtype, np.number) or np.issubdtype(value.dtype, np.complexfloating):
        raise UsageError(f"{where} holds {value.dtype} values; expected real numbers")
    return value


def finite(where: str, value: np.ndarray) -> np.ndarray:
    """``value`` if every entry is finite, else one line naming ``where``, the row and the value."""
    if np.issubdtype(value.dtype, np.floating) and value.size:
        bad = ~np.isfinite(value.reshape(len(value), -1)).all(1) if value.ndim else ~np.isfinite(value)
        if np.any(bad):
            row = int(np.argmax(bad))
            what = value.reshape(len(value), -1)[row] if value.ndim else value
            raise UsageError(f"{where} has a non-finite value ({what[~np.isfinite(what)].ravel()[0]}) at step {row}; "
                             "every value must be finite")
    return value


def as_float32(where: str, value) -> np.ndarray:
    """A low-dimensional signal as float32, refused when it is not numbers or not finite (also after the cast)."""
    return finite(where, cast(finite(where, numeric(where, value)), np.float32))


def cast(value: np.ndarray, dtype) -> np.ndarray:
    """``value.astype(dtype)`` without numpy's overflow warning (a second line on the console): a value
    beyond float32 becomes inf, which :func:`finite` then refuses in one line."""
    with np.errstate(over="ignore", invalid="ignore"):
        return value.astype(dtype)


def rows(where: str, value: np.ndarray, steps: int, width: int | None = None) -> np.ndarray:
    """``value`` if it has ``steps`` rows (and, given ``width``, is ``(steps, width)``), else one line."""
    if value.ndim == 0 or len(value) != steps:
        got = "a scalar" if value.ndim == 0 else f"{len(value)} steps"
        raise UsageError(f"{where} has {got} but the demo has {steps}; every array needs one row per step")
    if width is not None and (value.ndim != 2 or value.shape[1] != width):
        raise UsageError(f"{where} is {tuple(value.shape)}; expected ({steps}, {width})")
    return value


def images(where: str, value) -> np.ndarray:
    """Camera images as the store holds them: uint8 (T, H, W, 3), else one line naming ``where``."""
    value = np.asarray(value)
    if value.dtype != np.uint8 or value.ndim != 4 or value.shape[-1] != 3:
        raise UsageError(f"{where} is {value.dtype} {tuple(value.shape)}; images must be uint8 (T, H, W, 3)")
    return value


def finish(store: EpisodeStore, spec, source: str, attrs: dict) -> EpisodeStore:
    """Validate an imported ``store`` as :meth:`EpisodeStore.load` would, then add its stats and ``attrs``
    and check that it fits the task ``spec``."""
    store.validate(f"imported from {source}")
    store.check_fits(spec, "img" in store.data, source)  # before the task is written into its attrs
    store.attrs.update(task=spec.name, seed=0, camera=spec.camera if "img" in store.data else None,
                       stats=compute_stats(store.data, LOWDIM_KEYS), **attrs)
    store.validate(f"imported from {source}")  # the stats too
    return store


def shown(value) -> str:
    """A value from a file, for an error line: its repr, one line, at most 60 characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= 60 else text[:57] + "..."
