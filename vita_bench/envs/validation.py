"""Input checks shared by every environment: refuse a bad action or state instead of running it.

A NaN, an inf or a wrongly shaped array given to ``step`` or to a state-setting entry point
(PushT's ``reset(options={"reset_to_state": ...})``, the MuJoCo tasks' ``set_state``, ...) used to be
accepted: the physics then carried NaN for the rest of the episode (pymunk), or MuJoCo zeroed every
control with a BADCTRL warning, and a reshape could turn a (3, 7) batch into one 21-D action.
These checks raise :class:`ValueError` with one message naming the task, the expected shape and
the offending indices. They never clip, round or reshape: a valid input comes back as the same
numbers (converted to the requested float dtype only), so valid episodes are bit-for-bit unchanged.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces


def _as_float_array(values: Any, dtype, what: str, task_name: str, shape: tuple) -> np.ndarray:
    try:
        arr = np.asarray(values)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise ValueError(f"{task_name} {what} must be a numeric array of shape {shape}: {exc}") from None
    kind = arr.dtype.kind
    if kind not in "biuf":  # bool, ints, floats; not complex, strings or objects
        raise ValueError(
            f"{task_name} {what} must be a numeric array of shape {shape}, got dtype {arr.dtype}"
        )
    if dtype is None:
        return arr if kind == "f" else arr.astype(np.float64)
    return arr.astype(dtype, copy=False)


def _check_finite(arr: np.ndarray, what: str, task_name: str) -> None:
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{task_name} {what} contains NaN or inf at indices {bad}")


def check_action(action: Any, space: spaces.Box, task_name: str, dtype=None) -> np.ndarray:
    """``action`` as a float array of ``dtype`` (default: the space's), or ``ValueError``.

    The shape must be exactly ``space.shape`` (a list of the right length is fine; nothing is
    reshaped or broadcast) and every value finite. Bounds are not checked: each environment clips
    to its own range as before. Environments pass ``dtype=np.float64``, the precision they always
    computed in, so that a float64 action is not rounded to the space's float32.
    """
    shape = space.shape
    arr = _as_float_array(action, space.dtype if dtype is None else dtype, "action", task_name, shape)
    if arr.shape != shape:
        raise ValueError(f"{task_name} action must have shape {shape}, got {arr.shape}")
    _check_finite(arr, "action", task_name)
    return arr


def check_vector(values: Any, expected_len: int, what: str, task_name: str, dtype=np.float64) -> np.ndarray:
    """``values`` as a 1-D float array of length ``expected_len``, or ``ValueError``.

    For state vectors such as PushT's ``reset_to_state``. ``dtype=None`` keeps a float input's
    own dtype (integers become float64), for callers whose arithmetic depends on it.
    """
    shape = (expected_len,)
    arr = _as_float_array(values, dtype, what, task_name, shape)
    if arr.shape != shape:
        raise ValueError(f"{task_name} {what} must have shape {shape}, got {arr.shape}")
    _check_finite(arr, what, task_name)
    return arr


def check_scalar(value: Any, what: str, task_name: str) -> float:
    """``value`` as a finite Python float, or ``ValueError`` (a 0-d number only, not an array)."""
    arr = _as_float_array(value, np.float64, what, task_name, ())
    if arr.shape != ():
        raise ValueError(f"{task_name} {what} must be a single number, got shape {arr.shape}")
    if not np.isfinite(arr):
        raise ValueError(f"{task_name} {what} must be finite, got {float(arr)}")
    return float(arr)
