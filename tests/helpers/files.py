"""A snapshot of a directory tree (names, kinds, modes, bytes): to assert that a refused command
changed nothing that was there before."""

from __future__ import annotations

import os
from pathlib import Path


def tree(root: str | os.PathLike) -> dict[str, tuple]:
    """Every entry under ``root`` (``root`` itself included) -> (kind, mode, bytes or link target)."""
    root = Path(root)
    found = {}
    for path in [root, *sorted(root.rglob("*"))] if root.is_dir() else [root]:
        if not (path.exists() or path.is_symlink()):
            continue
        st = path.lstat()
        if path.is_symlink():
            found[str(path.relative_to(root.parent))] = ("link", st.st_mode, os.readlink(path))
        elif path.is_dir():
            found[str(path.relative_to(root.parent))] = ("dir", st.st_mode, None)
        else:
            found[str(path.relative_to(root.parent))] = ("file", st.st_mode, path.read_bytes())
    return found
