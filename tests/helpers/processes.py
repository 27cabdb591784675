"""Processes of a session: what a killed command leaves running (read from /proc, no ps needed)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def session_members(sid: int) -> list[tuple[int, str]]:
    """(pid, command line) of every live process of session ``sid`` (zombies excluded)."""
    members = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z" and int(fields[3]) == sid:  # state, ppid, pgrp, session
            members.append((int(entry.name), cmdline))
    return members


def wait_until(condition, timeout: float, interval: float = 0.5) -> bool:
    """Poll ``condition`` until it holds or ``timeout`` seconds pass; whether it held."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(interval)
    return condition()


def kill_all(members: list[tuple[int, str]]) -> None:
    """Clean up after a failed check: the test must not leave processes behind either."""
    for pid, _ in members:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
