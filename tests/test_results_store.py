"""The results store holds whole rows only: a cut last line or a garbage row is refused by every
reader and writer (eval, rl and sweep appends, leaderboard, plot leaderboard) in one line naming the
line, nothing is appended after it, and `vita-bench results repair` keeps the whole rows (the rest
goes, byte for byte, to a side file). Property-based (Hypothesis): random and mutated store files
never end in a traceback and are never changed by a reader or a refused writer."""

from __future__ import annotations

import pandas as pd
import pytest
from helpers.cli import one_error_line, vita_state
from helpers.results import dummy_episode, dummy_row, write_store
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vita_bench.cli import main
from vita_bench.errors import UsageError
from vita_bench.leaderboard.aggregate import leaderboard
from vita_bench.leaderboard.results import append_result, append_rows, check_store, episodes_path, read_results

QUICK_EVAL = ["--episodes", "1", "--envs", "1", "--vectorization", "sync"]


def _cut(path, keep_bytes_off: int = 25) -> bytes:
    data = path.read_bytes()
    path.write_bytes(data[:-keep_bytes_off])
    return data[:-keep_bytes_off]


def test_a_cut_last_line_is_refused_by_every_reader_and_writer(workdir, pusht_store_path, capsys):
    store = write_store(workdir / "results" / "results.csv", 3)
    cut = _cut(store)
    commands = [["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL], ["leaderboard", "--out", "board.csv"],
                ["plot", "leaderboard", "--out", "board"]]
    for argv in commands:
        assert main(argv) == 2, argv
        line = one_error_line(capsys)
        assert "results.csv line 4 is cut" in line and "vita-bench results repair" in line, line
    with pytest.raises(UsageError, match="line 4 is cut"):
        append_result(store, dummy_row(9))
    assert store.read_bytes() == cut and not (workdir / "runs").exists()  # refused before any training
    assert not (workdir / "board.csv").exists()


def test_a_cut_episode_file_is_refused_before_work(workdir, pusht_store_path, capsys):
    store = write_store(workdir / "results" / "results.csv", 2)
    cut = _cut(episodes_path(store), 3)
    assert main(["eval", *vita_state(pusht_store_path, 4), *QUICK_EVAL]) == 2
    assert "results_episodes.csv line 3 is cut" in one_error_line(capsys)
    assert episodes_path(store).read_bytes() == cut and not (workdir / "runs").exists()


@pytest.mark.parametrize("garbage, reason", [
    (b"garbage\n", "line 3 has 1 fields, expected"),
    (b"\n", "line 3 is empty"),
    (None, "line 3: column seed is 'x', not an integer"),
    (b"\xff\xfe,\n", "line 3 is not UTF-8 text"),
])
def test_a_garbage_row_is_one_line_not_a_traceback(workdir, capsys, garbage, reason):
    store = write_store(workdir / "results.csv", 1)
    if garbage is None:  # a row of the right width with a word where a number belongs
        garbage = store.read_bytes().splitlines(keepends=True)[1].replace(b",0,0,0,", b",x,0,0,", 1)
    store.write_bytes(store.read_bytes() + garbage)
    write_store(workdir / "other.csv", 1)
    before = store.read_bytes()
    for argv in (["leaderboard", "--results", "results.csv", "--out", "board.csv"],
                 ["plot", "leaderboard", "--results", "results.csv", "--out", "board"]):
        assert main(argv) == 2
        assert reason.replace(":", "") in one_error_line(capsys).replace(":", "")
    assert store.read_bytes() == before


def test_repair_keeps_the_whole_rows_and_the_cut_bytes(workdir, capsys):
    store = write_store(workdir / "results" / "results.csv", 3)
    whole = store.read_bytes()
    store.write_bytes(whole + b"garbage line\n")
    append_rows(workdir / "tmp.csv", [dummy_row(7).to_dict()], [dummy_episode(7).__dict__])
    half = (workdir / "tmp.csv").read_bytes().splitlines(keepends=True)[1][:40]
    store.write_bytes(store.read_bytes() + half)  # a crash cut the appended row
    assert main(["results", "repair", str(store)]) == 0
    out = capsys.readouterr().out
    assert "kept 6 whole rows; moved 2 cut or garbage lines" in out  # 3 rows + 3 episode rows
    assert store.read_bytes() == whole
    side = next(store.parent.glob("results.csv.rejected-*"))
    assert side.read_bytes() == b"garbage line\n" + half
    assert main(["results", "repair", str(store)]) == 0 and "nothing to repair" in capsys.readouterr().out
    append_result(store, dummy_row(8), [dummy_episode(8)])  # appends after whole rows again
    assert len(read_results(store)) == 4 and side.read_bytes() == b"garbage line\n" + half


def test_repair_refuses_a_foreign_file_untouched(workdir, capsys):
    (workdir / "notes.csv").write_bytes(b"a,b\n1,2\n3")
    assert main(["results", "repair", "notes.csv"]) == 2
    assert "is not a vita-bench results store" in one_error_line(capsys)
    assert (workdir / "notes.csv").read_bytes() == b"a,b\n1,2\n3" and len(list(workdir.iterdir())) == 1


# -- property-based: random and mutated stores ---------------------------------------------------
def _valid_store_bytes(tmp_path_factory) -> bytes:
    return write_store(tmp_path_factory.mktemp("valid") / "results.csv", 3).read_bytes()


@pytest.fixture(scope="module")
def valid_store(tmp_path_factory) -> bytes:
    return _valid_store_bytes(tmp_path_factory)


def _mutations():
    """A valid store's bytes, then cut, spliced with random bytes, lines dropped or duplicated."""
    def apply(data: bytes, kind: str, at: float, junk: bytes) -> bytes:
        k = int(at * len(data))
        lines = data.splitlines(keepends=True)
        j = min(int(at * len(lines)), len(lines) - 1)
        return {"cut": data[:k], "splice": data[:k] + junk + data[k:], "overwrite": data[:k] + junk + data[k + len(junk):],
                "drop_line": b"".join(lines[:j] + lines[j + 1:]), "repeat_line": b"".join(lines[:j + 1] + lines[j:]),
                "swap_comma": data[:k] + data[k:].replace(b",", b";", 1)}[kind]
    return st.tuples(st.sampled_from(["cut", "splice", "overwrite", "drop_line", "repeat_line", "swap_comma"]),
                     st.floats(0, 1), st.binary(min_size=1, max_size=12)), apply


BOUNDED = settings(max_examples=30, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.function_scoped_fixture])


def _never_a_traceback_never_a_change(path, data: bytes) -> None:
    path.write_bytes(data)
    for read in (read_results, check_store, lambda p: leaderboard(read_results(p))):
        try:
            read(path)
        except UsageError as exc:
            assert "\n" not in str(exc)
        assert path.read_bytes() == data  # a reader never changes the file
    try:
        append_result(path, dummy_row(99))
    except UsageError as exc:
        assert "\n" not in str(exc) and path.read_bytes() == data  # a refused writer neither
    else:
        assert path.read_bytes().startswith(data) and len(read_results(path)) >= 1


@BOUNDED
@given(mutation=_mutations()[0])
def test_mutated_stores_are_read_or_refused_in_one_line(tmp_path, valid_store, mutation):
    path = tmp_path / "results.csv"
    episodes_path(path).unlink(missing_ok=True)
    _never_a_traceback_never_a_change(path, _mutations()[1](valid_store, *mutation))


@BOUNDED
@given(data=st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
def test_random_bytes_are_read_or_refused_in_one_line(tmp_path, data):
    _never_a_traceback_never_a_change(tmp_path / "results.csv", data)


def test_whole_rows_written_by_the_store_read_back(tmp_path):
    store = write_store(tmp_path / "results.csv", 2)
    frame = read_results(store)
    assert list(frame.seed) == [0, 1] and isinstance(frame, pd.DataFrame)


def _older_version(store, dropped):
    """The store as a version before the ``dropped`` columns wrote it (those dropped from every line)."""
    import csv
    import io

    rows = list(csv.reader(io.StringIO(store.read_text())))
    keep = [i for i, name in enumerate(rows[0]) if name not in dropped]
    text = io.StringIO()
    csv.writer(text, lineterminator="\n").writerows([[r[i] for i in keep] for r in rows])
    store.write_text(text.getvalue())
    return store.read_bytes()


@pytest.mark.parametrize("dropped", [("runtime", "action_steps"), ("action_steps",)])
def test_a_store_of_an_earlier_version_is_read_refused_for_appends_and_upgraded_by_repair(workdir, capsys, dropped):
    store = write_store(workdir / "results" / "results.csv", 2)
    before = _older_version(store, dropped)
    frame = read_results(store)
    runtimes = ["eager", "eager"] if "runtime" in dropped else ["runtime0", "runtime1"]  # a kept column keeps its text
    assert list(frame["runtime"]) == runtimes and len(leaderboard(frame)) >= 1
    assert frame["action_steps"].isna().all()  # an older row: the policy's own count
    with pytest.raises(UsageError, match=f"written by an earlier vita-bench .*no {', '.join(dropped)} column.*results repair"):
        append_result(store, dummy_row(9))
    assert store.read_bytes() == before  # refused untouched
    assert main(["results", "repair", str(store)]) == 0
    assert "rewrote 1 file(s) of an earlier version" in capsys.readouterr().out
    upgraded = read_results(store)
    assert list(upgraded["runtime"]) == runtimes
    pd.testing.assert_frame_equal(upgraded, frame)  # every value kept
    append_result(store, dummy_row(9))
    assert len(read_results(store)) == 3
