"""A pickle reader that builds numpy arrays and plain values and nothing else.

A pickle names the callables that rebuild its objects, and ``pickle.load`` calls them: a file can
name ``os.system``. :class:`RestrictedUnpickler` resolves only an allow-list: numpy's array, dtype
and scalar constructors (they turn bytes into data and run nothing else) and, for the classes of a
known file layout (SB3's VecNormalize, say), :class:`Record` stand-ins that keep the state the file
gives them and run none of the class's code. Any other name ends the read with :class:`RefusedGlobal`
before anything is called.
"""

from __future__ import annotations

import io
import pickle
from collections.abc import Iterable

NUMPY_DATA = frozenset({
    (core, name) for core in ("numpy.core.multiarray", "numpy._core.multiarray") for name in ("_reconstruct", "scalar")
} | {(numeric, "_frombuffer") for numeric in ("numpy.core.numeric", "numpy._core.numeric")} | {
    ("numpy", "ndarray"), ("numpy", "dtype")})
"""numpy's pickle constructors of arrays (protocols 2-5), dtypes and scalars."""


def _latin1_bytes(text: str, encoding: str = "latin1") -> bytes:
    """Protocol 2 writes bytes as ``_codecs.encode(text, 'latin1')``; no other codec is looked up."""
    if encoding not in ("latin1", "latin-1") or not isinstance(text, str):
        raise pickle.UnpicklingError(f"_codecs.encode with {encoding!r} is not allowed")
    return text.encode("latin1")


PLAIN = {("collections", "OrderedDict"): dict, ("_codecs", "encode"): _latin1_bytes}
"""Plain values some pickles build with a named callable, built here by a builtin equivalent."""


class RefusedGlobal(pickle.UnpicklingError):
    """The pickle names a callable or class outside the allow-list."""

    def __init__(self, module: str, name: str):
        self.qualified = f"{module}.{name}"
        super().__init__(f"{self.qualified} is not on the allow-list")


class Record:
    """An inert stand-in for an allow-listed class: the file's arguments and state, and no behaviour."""

    kind = ""
    """The qualified name of the class the file named."""

    def __new__(cls, *args, **kwargs):
        record = super().__new__(cls)
        record.args, record.state = args, None
        return record

    def __init__(self, *args, **kwargs):
        pass

    def __setstate__(self, state) -> None:
        self.state = state

    def __repr__(self) -> str:
        return f"Record({self.kind})"


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays, plain values and :class:`Record` stand-ins for the classes in ``records``."""

    def __init__(self, file, records: Iterable[str] = ()):
        super().__init__(file)
        self._records = {name: type(name.rsplit(".", 1)[-1], (Record,), {"kind": name}) for name in records}

    def find_class(self, module: str, name: str):
        if (module, name) in NUMPY_DATA:
            return super().find_class(module, name)
        if (module, name) in PLAIN:
            return PLAIN[module, name]
        record = self._records.get(f"{module}.{name}")
        if record is None:
            raise RefusedGlobal(module, name)
        return record

    def persistent_load(self, pid):  # a file's persistent ids would need code of the writer's choosing
        raise pickle.UnpicklingError("persistent ids are not allowed")


def restricted_loads(data: bytes, records: Iterable[str] = ()):
    """``pickle.loads`` through :class:`RestrictedUnpickler`."""
    return RestrictedUnpickler(io.BytesIO(data), records).load()
