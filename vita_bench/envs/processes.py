"""How worker processes that build environments are started (demo recording, async evaluation).

A process forked from one that has rendered with EGL (``MUJOCO_GL=egl``) hangs in its first
``mujoco.Renderer``: it inherits Mesa's driver state, locks included, mid-use. So workers are
not forked from the caller; they come from a forkserver, a fresh process that has imported the
environment package once and never renders, which keeps starting a worker about as cheap as a
fork. A script that starts workers needs the usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import multiprocessing


def worker_start_method() -> str:
    """The multiprocessing start method for environment workers: forkserver (spawn where absent)."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return "spawn"
    multiprocessing.set_forkserver_preload(["vita_bench.envs"])  # no effect once the server runs
    return "forkserver"
