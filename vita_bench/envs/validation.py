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


# -- constructor arguments and reset options: refused with what is valid, before any work -------
def _whole(value: Any) -> int | None:
    """``value`` as an int when it is a whole number (an int, or a float/NumPy number equal to one), else None."""
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)) and np.isfinite(value) and float(value).is_integer():
        return int(value)
    return None


def check_image_size(value: Any, task_name: str, what: str = "image_size") -> tuple[int, int]:
    """``(H, W)`` with two whole numbers >= 1, or ``ValueError`` naming what is valid (a size of 0 or
    a negative one used to end in a cv2 or NumPy error deep in the renderer)."""
    try:
        h, w = value
    except (TypeError, ValueError):
        raise ValueError(f"{task_name} {what} must be (height, width), two whole numbers >= 1; got {value!r}") from None
    sides = _whole(h), _whole(w)
    if any(side is None or side < 1 for side in sides):
        raise ValueError(f"{task_name} {what} must be (height, width), two whole numbers >= 1; got {value!r}")
    return sides[0], sides[1]


def check_rate(value: Any, what: str, task_name: str, maximum: float) -> float:
    """A rate in Hz: a finite number in ``(0, maximum]``, or ``ValueError`` (0 divided by zero, NaN
    failed in ``int()``, a negative rate was accepted)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{task_name} {what} must be a number of Hz in (0, {maximum:g}], got {value!r}")
    rate = float(value)
    if not np.isfinite(rate) or rate <= 0 or rate > maximum:
        raise ValueError(f"{task_name} {what} must be a number of Hz in (0, {maximum:g}], got {value!r}")
    return rate


def check_reset_options(options: Any, valid: dict[str, str], task_name: str) -> dict[str, Any]:
    """``reset(options=...)`` as a dict whose keys are all in ``valid`` (name -> what it does), or a
    ``TypeError`` / ``ValueError`` naming the valid keys: an option that is not understood is refused,
    never ignored. ``None`` is no options."""
    accepted = ", ".join(f"{name} ({does})" for name, does in valid.items()) or "none"
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"{task_name} reset options must be a dict or None, got {type(options).__name__} "
                        f"{options!r}; valid keys: {accepted}")
    unknown = [key for key in options if key not in valid]
    if unknown:
        raise ValueError(f"{task_name} reset got unknown option(s) {', '.join(map(repr, unknown))}; "
                         f"valid keys: {accepted}")
    return options
