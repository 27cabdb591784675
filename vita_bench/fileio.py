"""Safe file writes: atomic replacement, a cross-process lock, and an early writability check.

Every file vita-bench writes for keeps (results, leaderboards, checkpoints, episode stores) goes
through here, so they all share one behaviour:

- :func:`atomic_write` writes a temporary file ``.<name>.<random>.tmp`` in the target's directory
  and renames it over the target: a reader sees the old file or the new one, never half of one.
  A new file gets the mode ``0o666 & ~umask`` (as ``open`` would give it; ``mkstemp`` alone would
  leave 0600), an existing file keeps its mode. On any failure, ``KeyboardInterrupt`` included,
  the temporary file is removed and the target is untouched; an ``OSError`` becomes one
  :class:`~vita_bench.errors.UsageError` line ``cannot write <path>: <reason>``.
- :func:`atomic_write_dir` does the same for a directory (an episode store).
- :func:`locked` holds an exclusive ``flock`` on ``.<name>.lock`` beside the target, so that
  read-modify-write sequences of several processes do not lose updates.
- :func:`check_writable` refuses an unwritable target before long work starts.
- :func:`check_apart` refuses an output that is, contains or is inside its input.
- :func:`remove_stale_temps` deletes the temporary files a killed process left behind.

POSIX only (``fcntl``), as the rest of vita-bench.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import glob
import os
import re
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from vita_bench.errors import UsageError

TEMP_SUFFIX = ".tmp"
LOCK_SUFFIX = ".lock"


# -- modes -------------------------------------------------------------------------------------
def current_umask() -> int:
    """The process's umask, read without changing it where ``/proc`` allows (thread-safe)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)  # no /proc: the classic read-and-restore
    os.umask(mask)
    return mask


def _target_mode(path: Path, default: int) -> int:
    """The mode the replacement gets: the existing target's, else ``default & ~umask``."""
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        return default & ~current_umask()


# -- names -------------------------------------------------------------------------------------
def temp_prefix(path: str | os.PathLike) -> str:
    return f".{Path(path).name}."


def lock_path(path: str | os.PathLike) -> Path:
    """The sidecar lock file of ``path``: ``.<name>.lock`` in the same directory."""
    path = Path(path)
    return path.parent / f".{path.name}{LOCK_SUFFIX}"


def _reason(exc: OSError) -> str:
    reason = exc.strerror or str(exc) or type(exc).__name__
    return " ".join(str(reason).split())  # one line, whatever the OS said


def _usage_error(path: Path, exc: OSError) -> UsageError:
    return UsageError(f"cannot write {path}: {_reason(exc)}")


def _make_parent(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: cannot create its directory {path.parent}: {_reason(exc)}") from exc
    if not path.parent.is_dir():
        raise UsageError(f"cannot write {path}: {path.parent} is not a directory")


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink()


def _fsync(path: Path) -> None:
    """Make a file's bytes (or a directory's rename) durable; not every file system lets a
    directory be opened or synced, so failures are ignored."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


# -- atomic writes -----------------------------------------------------------------------------
def _new_temp(path: Path) -> Path:
    """An empty temporary file beside ``path`` (creating its parent), or one UsageError line."""
    if path.is_dir():
        raise UsageError(f"cannot write {path}: it is a directory")
    _make_parent(path)
    try:
        fd, name = tempfile.mkstemp(prefix=temp_prefix(path), suffix=TEMP_SUFFIX, dir=path.parent)
    except OSError as exc:
        raise UsageError(f"cannot write {path}: directory {path.parent} is not writable ({_reason(exc)})") from exc
    os.close(fd)
    return Path(name)


def atomic_write(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Write ``path`` atomically: ``write(tmp)`` fills a temporary file beside it, which then replaces it.

    ``write`` receives the temporary file's path (the file exists, empty; ``write`` may truncate
    or replace it). Returns ``path``. Raises :class:`UsageError` for an ``OSError`` (a read-only
    or full disk, a missing permission, ``path`` being a directory); any other exception from
    ``write`` propagates unchanged. In every failure the temporary file is gone and ``path`` is
    as it was.
    """
    path = Path(path)
    tmp = _new_temp(path)
    try:
        write(tmp)
        os.chmod(tmp, _target_mode(path, 0o666))
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        _remove(tmp)
        if isinstance(exc, OSError):
            raise _usage_error(path, exc) from exc
        raise
    _fsync(path.parent)
    return path


def atomic_write_dir(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Write the directory ``path`` atomically: ``write(tmp)`` fills an empty temporary directory.

    An existing ``path`` is renamed aside first and removed after the new one is in place (a
    directory cannot be renamed over a non-empty one), so for a moment neither exists, but a
    reader never sees a half-written one. A new directory gets ``0o777 & ~umask``, an existing one
    keeps its mode. Errors as :func:`atomic_write`.
    """
    path = Path(path)
    _make_parent(path)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=temp_prefix(path), suffix=TEMP_SUFFIX, dir=path.parent))
    except OSError as exc:
        raise _usage_error(path, exc) from exc
    old = None
    try:
        write(tmp)
        os.chmod(tmp, _target_mode(path, 0o777))
        if path.exists() or path.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=temp_prefix(path) + "old.", suffix=TEMP_SUFFIX, dir=path.parent))
            os.replace(path, old / path.name)
        try:
            os.replace(tmp, path)
        except BaseException:
            if old is not None:  # put the old one back
                with contextlib.suppress(OSError):
                    os.replace(old / path.name, path)
            raise
    except BaseException as exc:
        _remove(tmp)
        if old is not None and not (old / path.name).exists():  # else the old one could not be put back
            _remove(old)
        if isinstance(exc, OSError):
            raise _usage_error(path, exc) from exc
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    _fsync(path.parent)
    return path


def _process_start_time() -> float:
    """Wall-clock start of this process (Linux ``/proc``), else when this module was imported."""
    try:
        with open("/proc/self/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        ticks = int(fields[19])  # field 22 of stat(5): starttime, counted after the comm field
        with open("/proc/stat") as f:
            btime = next(int(line.split()[1]) for line in f if line.startswith("btime"))
        return btime + ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError, StopIteration):
        return _IMPORTED


_IMPORTED = time.time()


def _newest_mtime(path: Path) -> float:
    newest = path.lstat().st_mtime
    if path.is_dir() and not path.is_symlink():
        for root, dirs, files in os.walk(path):
            for name in dirs + files:
                with contextlib.suppress(OSError):
                    newest = max(newest, os.lstat(os.path.join(root, name)).st_mtime)
    return newest


def remove_stale_temps(path: str | os.PathLike, older_than: float | None = None) -> list[Path]:
    """Delete the ``.<name>.*.tmp`` files and directories beside ``path`` that a killed writer left.

    Only those last modified before ``older_than`` (a ``time.time()`` value; default: this
    process's start) go, so a temporary file another running writer is filling right now is
    kept; pass ``older_than=float("inf")`` to remove all of them (e.g. while holding
    :func:`locked`, when every writer takes the lock). Returns what was removed.
    """
    path = Path(path)
    cutoff = _process_start_time() if older_than is None else older_than
    # Exactly the names mkstemp/mkdtemp give here: no dot in the random part, so the temporary
    # files of a sibling "results.csv.bak" are not taken for those of "results.csv".
    ours = re.compile(rf"{re.escape(temp_prefix(path))}(old\.)?[A-Za-z0-9_]+{re.escape(TEMP_SUFFIX)}")
    removed = []
    with contextlib.suppress(OSError):
        for candidate in path.parent.glob(f"{glob.escape(temp_prefix(path))}*{TEMP_SUFFIX}"):
            if not ours.fullmatch(candidate.name):
                continue
            try:
                if _newest_mtime(candidate) >= cutoff:
                    continue
            except OSError:
                continue
            _remove(candidate)
            removed.append(candidate)
    return removed


# -- locking -----------------------------------------------------------------------------------
@contextlib.contextmanager
def locked(path: str | os.PathLike, blocking: bool = True) -> Iterator[Path]:
    """Hold an exclusive lock for ``path`` (``flock`` on ``.<name>.lock`` beside it); blocks until free.

    Every process that reads, changes and rewrites ``path`` under this lock sees the others'
    updates. The lock file is created with ``0o666 & ~umask`` and left in place (removing it
    would let two processes lock different files). Not reentrant: taking it again in the same
    process while held blocks forever. With ``blocking=False`` a lock held elsewhere is one
    :class:`UsageError` line instead of a wait.
    """
    path = Path(path)
    _make_parent(path)
    lock = lock_path(path)
    try:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
    except OSError as exc:
        raise UsageError(f"cannot lock {path}: cannot open {lock}: {_reason(exc)}") from exc
    try:
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
                break
            except BlockingIOError as exc:
                raise UsageError(f"{path} is in use by another vita-bench process (it holds {lock})") from exc
            except InterruptedError:
                continue
            except OSError as exc:
                if exc.errno == errno.EINTR:
                    continue
                raise UsageError(f"cannot lock {path}: {_reason(exc)}") from exc
        try:
            yield path
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


# -- checks ------------------------------------------------------------------------------------
def check_writable(path: str | os.PathLike) -> Path:
    """Refuse, with one :class:`UsageError` line, a ``path`` that :func:`atomic_write` could not write.

    Call it before long work (training, an evaluation) whose result goes to ``path``. It creates
    the parent directory if needed and proves it writable by creating and deleting a temporary
    file there (permission bits alone say nothing for root, or on a read-only mount).
    """
    path = Path(path)
    with contextlib.suppress(OSError):
        os.unlink(_new_temp(path))
    return path


def check_apart(source: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Refuse, in one line, an output ``out`` that is, contains or is inside ``source`` (symlinks followed).

    Writing such an output replaces or corrupts the input it is made from (an atomic directory write
    renames the whole target aside), so a conversion checks it before reading anything.
    """
    src, dst = Path(os.path.realpath(source)), Path(os.path.realpath(out))
    relation = "is" if dst == src else "is inside" if src in dst.parents else "contains" if dst in src.parents else None
    if relation is not None:
        raise UsageError(f"--out {out} {relation} the input {source}: writing it would destroy the input; "
                         "give an output path outside it")
    return Path(out)
