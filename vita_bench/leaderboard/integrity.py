"""Whole rows only: the line-by-line check of a results store (or its episode file) under its header.

A store is appended to by whole lines, so every record after the header is a complete line (it
ends with a line break) with exactly the schema's fields, each of its column's kind. A line cut
by a crash or a full disk, or a garbage line, fails that check; :func:`scan` finds every such
line (for ``vita-bench results repair``) and :func:`check_body` refuses the first one in one line
naming it (for every reader and writer).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from vita_bench.errors import UsageError
from vita_bench.leaderboard.schema import Kind


@dataclass
class BadRecord:
    line: int
    """1-based number of the record's first line in the file."""
    text: bytes
    """The record's bytes as they are in the file."""
    reason: str


@dataclass
class Scan:
    header: bytes
    whole: list[bytes] = field(default_factory=list)
    """The bytes of every whole, well-formed record, in file order."""
    bad: list[BadRecord] = field(default_factory=list)


def _value_problem(value: str, kind: Kind) -> str | None:
    """Why ``value`` cannot be a value of ``kind``; ``None`` when it can."""
    if value == "":
        return None if kind.optional or kind.type == "str" and not kind.required else "is empty"
    if kind.type == "int":
        try:
            number = float(value)
        except ValueError:
            return f"is {value[:20]!r}, not an integer"
        return None if math.isfinite(number) and number.is_integer() else f"is {value[:20]!r}, not an integer"
    if kind.type == "float":
        try:
            float(value)
        except ValueError:
            return f"is {value[:20]!r}, not a number"
        return None
    if kind.type == "bool":
        return None if value in ("True", "False") else f"is {value[:20]!r}, not True or False"
    return None


def _record_problem(fields: list[str], columns: Sequence[str], kinds: dict[str, Kind]) -> str | None:
    if not fields or fields == [""]:
        return "is empty"
    if len(fields) != len(columns):
        return f"has {len(fields)} fields, expected {len(columns)}"
    for name, value in zip(columns, fields):
        problem = _value_problem(value, kinds[name])
        if problem:
            return f"column {name} {problem}"
    return None


class _Lines:
    """The file's lines after the header, decoded one at a time; ``taken`` holds the bytes of the
    lines the current record was read from."""

    def __init__(self, lines: list[bytes]):
        self.lines, self.position, self.taken = lines, 1, []

    def __iter__(self) -> Iterator[str]:
        return self

    def __next__(self) -> str:
        if self.position >= len(self.lines):
            raise StopIteration
        raw = self.lines[self.position]
        self.position += 1
        self.taken.append(raw)
        return raw.decode("utf-8")


def scan(data: bytes, columns: Sequence[str], kinds: dict[str, Kind]) -> Scan:
    """Every record after the header of ``data`` (a store's bytes), whole or bad, with its line number."""
    lines = data.splitlines(keepends=True)
    result = Scan(header=lines[0] if lines else b"")
    if lines and not lines[0].endswith((b"\n", b"\r")):  # a row appended now would join the header's line
        result.bad.append(BadRecord(1, b"", "(the header) is cut (it does not end with a line break)"))
    source = _Lines(lines)
    while source.position < len(lines):
        first, source.taken = source.position + 1, []  # line numbers are 1-based
        try:
            fields = next(csv.reader(source))
        except UnicodeDecodeError:
            result.bad.append(BadRecord(first, b"".join(source.taken), "is not UTF-8 text"))
            continue
        except csv.Error as exc:
            result.bad.append(BadRecord(first, b"".join(source.taken), f"is not CSV ({exc})"))
            continue
        except StopIteration:
            break
        text = b"".join(source.taken)
        problem = "is cut (it does not end with a line break)" if not text.endswith((b"\n", b"\r")) else \
            _record_problem(fields, columns, kinds)
        if problem:
            result.bad.append(BadRecord(first, text, problem))
        else:
            result.whole.append(text)
    return result


def first_problem(path: Path, columns: Sequence[str], kinds: dict[str, Kind]) -> BadRecord | None:
    """The first bad record of the store file ``path`` (header already checked), or ``None``."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise UsageError(f"results store {path} is unreadable ({exc.strerror or type(exc).__name__}); "
                         "it was left untouched") from exc
    found = scan(data, columns, kinds).bad
    return found[0] if found else None


def check_body(path: Path, columns: Sequence[str], kinds: dict[str, Kind], store: Path) -> None:
    """Refuse, in one line naming the line, a store file with any record that is not a whole row."""
    bad = first_problem(path, columns, kinds)
    if bad is not None:
        raise UsageError(f"results store {path} line {bad.line} {bad.reason}; it was left untouched and nothing "
                         f"is appended after it: `vita-bench results repair {store}` keeps the whole rows and "
                         "moves the rest to a side file")
