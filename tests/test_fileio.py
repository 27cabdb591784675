"""vita_bench.fileio: atomic writes keep modes and leave nothing behind, the lock excludes, checks refuse early."""

from __future__ import annotations

import errno
import multiprocessing
import os
import stat
import tempfile
import time

import pytest

from vita_bench import fileio
from vita_bench.errors import UsageError


@pytest.fixture
def umask_002():
    old = os.umask(0o002)
    try:
        yield
    finally:
        os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def siblings(path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir())


def write_text(text):
    def write(tmp):
        tmp.write_text(text)

    return write


def test_new_file_mode_follows_the_umask(tmp_path, umask_002):
    target = tmp_path / "results.csv"
    assert fileio.atomic_write(target, write_text("a,b\n")) == target
    assert target.read_text() == "a,b\n"
    assert mode(target) == 0o664
    assert siblings(target) == ["results.csv"]
    os.umask(0o027)
    other = tmp_path / "other.csv"
    fileio.atomic_write(other, write_text("x"))
    assert mode(other) == 0o640


def test_rewrite_keeps_the_existing_mode(tmp_path, umask_002):
    target = tmp_path / "results.csv"
    target.write_text("old")
    os.chmod(target, 0o604)
    fileio.atomic_write(target, write_text("new"))
    assert target.read_text() == "new" and mode(target) == 0o604


def test_write_receives_a_recognisable_temp_file_in_the_same_directory(tmp_path):
    target = tmp_path / "sub" / "ckpt.pt"
    seen = []

    def write(tmp):
        seen.append(tmp)
        assert tmp.exists() and tmp.parent == target.parent
        tmp.write_bytes(b"x")

    fileio.atomic_write(target, write)
    assert seen[0].name.startswith(".ckpt.pt.") and seen[0].name.endswith(".tmp")
    assert not seen[0].exists()


@pytest.mark.parametrize("exc", [RuntimeError("boom"), KeyboardInterrupt()])
def test_failing_write_leaves_the_target_and_no_temp(tmp_path, exc):
    target = tmp_path / "results.csv"
    target.write_text("old")

    def write(tmp):
        tmp.write_text("half")
        raise exc

    with pytest.raises(type(exc)):
        fileio.atomic_write(target, write)
    assert target.read_text() == "old"
    assert siblings(target) == ["results.csv"]


def test_enospc_on_replace_is_one_usage_line_and_leaves_nothing(tmp_path, monkeypatch):
    target = tmp_path / "results.csv"
    target.write_text("old")

    def full(src, dst):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fileio.os, "replace", full)
    with pytest.raises(UsageError) as info:
        fileio.atomic_write(target, write_text("new"))
    message = str(info.value)
    assert message == f"cannot write {target}: {os.strerror(errno.ENOSPC)}" and "\n" not in message
    assert target.read_text() == "old"
    assert siblings(target) == ["results.csv"]


def test_oserror_inside_write_becomes_a_usage_error(tmp_path):
    target = tmp_path / "results.csv"

    def write(tmp):
        raise PermissionError(errno.EACCES, "Permission denied", str(tmp))

    with pytest.raises(UsageError, match=r"^cannot write .*results\.csv: Permission denied$"):
        fileio.atomic_write(target, write)
    assert siblings(target) == []


def test_directory_target_and_unwritable_directory_are_usage_errors(tmp_path, monkeypatch):
    (tmp_path / "adir").mkdir()
    with pytest.raises(UsageError, match="is a directory"):
        fileio.atomic_write(tmp_path / "adir", write_text("x"))

    def read_only(*args, **kwargs):
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    with pytest.raises(UsageError, match=rf"cannot write .*x.csv: directory .* is not writable \({os.strerror(errno.EROFS)}\)$"):
        fileio.atomic_write(tmp_path / "x.csv", write_text("x"))


def test_atomic_write_dir_replaces_a_directory_whole(tmp_path, umask_002):
    target = tmp_path / "demos.zarr"

    def fill(text):
        def write(tmp):
            (tmp / "a").write_text(text)

        return write

    fileio.atomic_write_dir(target, fill("one"))
    assert mode(target) == 0o775 and (target / "a").read_text() == "one"
    os.chmod(target, 0o750)
    fileio.atomic_write_dir(target, fill("two"))
    assert (target / "a").read_text() == "two" and mode(target) == 0o750
    assert siblings(target) == ["demos.zarr"]

    def broken(tmp):
        (tmp / "a").write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fileio.atomic_write_dir(target, broken)
    assert (target / "a").read_text() == "two" and siblings(target) == ["demos.zarr"]


def test_remove_stale_temps(tmp_path):
    target = tmp_path / "results.csv"
    target.write_text("keep")
    stale = tmp_path / ".results.csv.abc123.tmp"
    stale.write_text("left by a killed writer")
    stale_dir = tmp_path / ".results.csv.def456.tmp"
    (stale_dir / "data").mkdir(parents=True)
    unrelated = tmp_path / ".other.csv.abc123.tmp"
    unrelated.write_text("not ours")
    sibling = tmp_path / ".results.csv.bak.abc123.tmp"  # a temp of "results.csv.bak"
    sibling.write_text("not ours either")
    old = time.time() - 3600
    for p in (stale, stale_dir, stale_dir / "data", unrelated, sibling):
        os.utime(p, (old, old))
    fresh = tmp_path / ".results.csv.fresh.tmp"
    fresh.write_text("a running writer's")

    removed = fileio.remove_stale_temps(target)
    assert sorted(p.name for p in removed) == sorted([stale.name, stale_dir.name])
    assert siblings(target) == [".other.csv.abc123.tmp", ".results.csv.bak.abc123.tmp", ".results.csv.fresh.tmp",
                                "results.csv"]
    fileio.remove_stale_temps(target, older_than=float("inf"))
    assert siblings(target) == [".other.csv.abc123.tmp", ".results.csv.bak.abc123.tmp", "results.csv"]


def _increment(path: str, cycles: int, use_lock: bool) -> None:
    """Read, increment and rewrite a counter ``cycles`` times (a worker process)."""
    for _ in range(cycles):
        lock = fileio.locked(path) if use_lock else _nothing()
        with lock:
            with open(path) as f:
                value = int(f.read())
            time.sleep(0.002)  # widen the race window
            fileio.atomic_write(path, write_text(str(value + 1)))


class _nothing:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_locked_excludes_other_processes(tmp_path, umask_002):
    counter = tmp_path / "counter"
    counter.write_text("0")
    ctx = multiprocessing.get_context("fork")  # separate processes at once; they only read and write files
    workers = [ctx.Process(target=_increment, args=(str(counter), 10, True)) for _ in range(6)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(120)
    assert [w.exitcode for w in workers] == [0] * 6
    assert counter.read_text() == "60"
    lock = fileio.lock_path(counter)
    assert lock.name == ".counter.lock" and mode(lock) == 0o664


def test_locked_blocks_a_second_holder(tmp_path):
    import fcntl

    target = tmp_path / "results.csv"
    with fileio.locked(target):
        fd = os.open(fileio.lock_path(target), os.O_RDWR)
        try:
            with pytest.raises(BlockingIOError):
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        finally:
            os.close(fd)
    fd = os.open(fileio.lock_path(target), os.O_RDWR)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free again
    finally:
        os.close(fd)


def test_check_writable_accepts_and_creates_the_parent(tmp_path):
    target = tmp_path / "new" / "deeper" / "results.csv"
    assert fileio.check_writable(target) == target
    assert target.parent.is_dir() and list(target.parent.iterdir()) == []


def test_check_writable_refuses_a_directory(tmp_path):
    with pytest.raises(UsageError, match=f"^cannot write {tmp_path}: it is a directory$"):
        fileio.check_writable(tmp_path)


def test_check_writable_refuses_a_parent_that_cannot_be_created(tmp_path):
    (tmp_path / "file").write_text("a file, not a directory")
    with pytest.raises(UsageError, match="cannot create its directory") as info:
        fileio.check_writable(tmp_path / "file" / "results.csv")
    assert "\n" not in str(info.value)


def test_check_writable_refuses_an_unwritable_directory(tmp_path, monkeypatch):
    def denied(*args, **kwargs):
        raise PermissionError(errno.EACCES, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", denied)
    with pytest.raises(UsageError, match=r"^cannot write .*results\.csv: directory .* is not writable "
                                         r"\(Permission denied\)$"):
        fileio.check_writable(tmp_path / "results.csv")


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root ignores directory mode bits")
def test_check_writable_refuses_a_0500_directory(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    try:
        with pytest.raises(UsageError, match="is not writable"):
            fileio.check_writable(ro / "results.csv")
        with pytest.raises(UsageError, match="cannot write"):
            fileio.atomic_write(ro / "results.csv", write_text("x"))
    finally:
        os.chmod(ro, 0o700)
