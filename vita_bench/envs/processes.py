"""How worker processes that build environments are started (demo recording, async evaluation).

A process forked from one that has rendered with EGL (``MUJOCO_GL=egl``) hangs in its first
``mujoco.Renderer``: it inherits Mesa's driver state, locks included, mid-use. So workers are
not forked from the caller; they come from a forkserver, a fresh process that has imported the
environment package once and never renders, which keeps starting a worker about as cheap as a
fork. A script that starts workers needs the usual ``if __name__ == "__main__":`` guard.

A worker's parent is the forkserver, not the process that asked for it, and the forkserver and the
resource tracker live as long as any worker holds their pipes: killed with ``kill -9``, the caller
would leave all of them running under PID 1. So each worker watches the caller
(:func:`die_with`) and exits when it is gone; the forkserver and the tracker then see their
pipes close and exit too.
"""

from __future__ import annotations

import multiprocessing
import os
import select
import threading
import time

WATCH_INTERVAL_S = 1.0
"""How often a worker looks for its caller where ``pidfd_open`` is unavailable."""


def worker_start_method() -> str:
    """The multiprocessing start method for environment workers: forkserver (spawn where absent)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    multiprocessing.set_forkserver_preload(["vita_bench.envs"])  # no effect once the server runs
    return "forkserver"


def _caller_gone(pid: int) -> None:
    """Block until process ``pid`` has exited."""
    try:
        fd = os.pidfd_open(pid)  # Linux >= 5.3: readable once the process exits
    except ProcessLookupError:
        return
    except (AttributeError, OSError):  # no pidfd here: poll
        while True:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return
            except PermissionError:
                pass
            time.sleep(WATCH_INTERVAL_S)
    try:
        select.select([fd], [], [])
    finally:
        os.close(fd)


def die_with(pid: int) -> None:
    """In a worker: exit at once (no cleanup: there is no one to report to) when process ``pid``,
    the caller that started the pool, exits, however it died."""
    def watch() -> None:
        _caller_gone(pid)
        os._exit(1)

    threading.Thread(target=watch, name=f"die-with-{pid}", daemon=True).start()
