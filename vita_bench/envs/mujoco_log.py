"""MuJoCo's warnings as Python warnings, and no ``MUJOCO_LOG.TXT`` in the user's directory.

MuJoCo's default warning handler prints ``WARNING: ...`` to stdout and appends the message to
``MUJOCO_LOG.TXT`` in the current working directory (simulation warnings: ``Nan, Inf or huge value
in CTRL`` (BADCTRL), ``... in QACC``, contact buffer full, ...). The Python bindings let a program
replace that handler (``mujoco.set_mju_user_warning``); a user handler is called instead of the
default one, so nothing is printed or written. :func:`route_mujoco_warnings` installs one that
re-issues each message as a :class:`MujocoWarning` through :func:`warnings.warn`, so it reaches
the usual warning filters, pytest's summary and logging's ``captureWarnings``.

Every MuJoCo task family (AV-ALOHA, Robomimic, CloseBox) calls it when its environment module is
imported. The handler is process-wide (one C function pointer); a handler the program installed
itself is left in place. Turning ``MujocoWarning`` into an error (``-W error``) makes the MuJoCo
call that warned raise it.

MuJoCo *errors* need nothing here: the bindings already raise them as Python exceptions and do
not write the log file.
"""

from __future__ import annotations

import warnings


class MujocoWarning(RuntimeWarning):
    """A warning issued by the MuJoCo engine (e.g. BADCTRL: a NaN/inf control)."""


def _warn(message: str) -> None:
    # stacklevel 2: the Python line that called into MuJoCo (mj_step, mj_forward, ...)
    warnings.warn(f"MuJoCo: {message}", MujocoWarning, stacklevel=2)


def route_mujoco_warnings() -> bool:
    """Install the Python-warning handler unless another user handler is set; idempotent.

    Returns whether MuJoCo's warnings now go to :func:`warnings.warn` (``False`` when the program
    has its own handler, which is kept).
    """
    import mujoco

    current = mujoco.get_mju_user_warning()
    if current is None:
        mujoco.set_mju_user_warning(_warn)
        return True
    return current is _warn
