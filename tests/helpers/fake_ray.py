"""An in-process stand-in for the part of Ray the sweep driver uses: each task runs when the driver
waits for it, in this process (its job subprocess still runs for real). Sweep tests about what the
driver records need no Ray cluster, whose workers run at nice 15 and starve on a loaded machine."""

from __future__ import annotations

import types


class _Ref:
    def __init__(self, fn, args):
        self.fn, self.args, self.value, self.error, self.done = fn, args, None, None, False

    def run(self):
        if not self.done:
            try:
                self.value = self.fn(*self.args)
            except Exception as exc:  # as Ray would hand it to ray.get
                self.error = exc
            self.done = True
        return self


class _Remote:
    def __init__(self, fn):
        self.fn = fn

    def remote(self, *args):
        return _Ref(self.fn, args)


def fake_ray() -> types.ModuleType:
    """A module object to put at ``sys.modules["ray"]``."""
    ray = types.ModuleType("ray")
    exceptions = types.ModuleType("ray.exceptions")

    class RayError(Exception):
        pass

    exceptions.RayError = RayError
    ray.exceptions = exceptions
    ray.is_initialized = lambda: True  # the driver then neither starts nor shuts down anything
    ray.remote = lambda **resources: _Remote
    ray.wait = lambda refs, num_returns=1: ([refs[0].run()], refs[1:])
    ray.cancel = lambda ref, force=False: None
    ray.get_gpu_ids = lambda: []
    ray.nodes = lambda: [{"Alive": True, "Resources": {"CPU": 64.0}}]  # one node that can run any CPU job

    def get(ref):
        if ref.run().error is not None:
            raise ref.error
        return ref.value

    ray.get = get
    return ray
