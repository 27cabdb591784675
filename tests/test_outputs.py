"""The one output rule (vita_bench/outputs.py), for every command that writes an output path: a foreign
file or non-empty foreign directory is refused in one line and left untouched, a file is never replaced
by a directory or the other way round, a table is never written over a results store, and what
vita-bench itself wrote there is replaced (issue 28, items 1 and 2)."""

from __future__ import annotations

import shutil

import pytest
from helpers.cli import one_error_line
from helpers.files import tree
from helpers.interchange import can_file
from helpers.tables import results_store

from vita_bench.cli import main


def users_folder(path):
    path.mkdir()
    (path / "thesis.tex").write_text("my thesis\n")
    (path / "notes").mkdir()
    (path / "notes" / "a.txt").write_text("keep me\n")
    return path


def assert_refused(capsys, rc, before, path, *words):
    line = one_error_line(capsys)
    assert rc == 2 and str(path) in line and all(w in line for w in words), line
    assert tree(path) == before


# -- export ------------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["lerobot", "robomimic"])
def test_export_never_replaces_a_users_folder_or_file(workdir, pusht_store_path, capsys, fmt):
    folder = users_folder(workdir / "mine")
    before = tree(folder)
    assert_refused(capsys, main(["export", fmt, str(pusht_store_path), "--out", str(folder)]), before, folder,
                   "left untouched")
    paper = workdir / "paper.pdf"
    paper.write_bytes(b"%PDF-1.4 not yours")
    paper.chmod(0o644)
    before = tree(paper)
    assert_refused(capsys, main(["export", fmt, str(pusht_store_path), "--out", str(paper)]), before, paper,
                   "left untouched")


def test_export_replaces_its_own_earlier_export_and_fills_an_empty_folder(workdir, pusht_store_path):
    (workdir / "empty").mkdir()
    assert main(["export", "lerobot", str(pusht_store_path), "--out", "empty"]) == 0
    assert main(["export", "lerobot", str(pusht_store_path), "--out", "empty"]) == 0  # its own: replaced
    assert (workdir / "empty" / "meta" / "info.json").is_file()
    assert main(["export", "robomimic", str(pusht_store_path), "--out", "a.hdf5"]) == 0
    assert main(["export", "robomimic", str(pusht_store_path), "--out", "a.hdf5"]) == 0


def test_an_export_of_another_kind_is_not_replaced(workdir, pusht_store_path, capsys):
    """A robomimic file is not a LeRobot directory; a robomimic file not written by vita-bench is foreign."""
    assert main(["export", "robomimic", str(pusht_store_path), "--out", "a.hdf5"]) == 0
    before = tree(workdir / "a.hdf5")
    assert_refused(capsys, main(["export", "lerobot", str(pusht_store_path), "--out", str(workdir / "a.hdf5")]),
                   before, workdir / "a.hdf5", "is a file")
    theirs = can_file(workdir / "can_ph.hdf5")
    before = tree(theirs)
    assert_refused(capsys, main(["export", "robomimic", str(pusht_store_path), "--out", str(theirs)]),
                   before, theirs, "not a robomimic file written by vita-bench")


# -- demos and import --------------------------------------------------------------------------
def test_demos_out_never_replaces_a_file_or_a_users_folder(workdir, capsys):
    note = workdir / "note.txt"
    note.write_text("mine\n")
    before = tree(note)
    demos = ["demos", "--task", "PushT", "--episodes", "1", "--no-images", "--workers", "1", "--quiet"]
    assert_refused(capsys, main([*demos, "--out", str(note)]), before, note, "is a file")
    folder = users_folder(workdir / "mine")
    before = tree(folder)
    assert_refused(capsys, main([*demos, "--out", str(folder)]), before, folder, "non-empty directory")


def test_import_replaces_an_episode_store_only(workdir, pusht_store_path, capsys):
    source = can_file(workdir / "can.hdf5", images=False)
    note = workdir / "note.txt"
    note.write_text("mine\n")
    before = tree(note)
    assert_refused(capsys, main(["import", "robomimic", str(source), "--task", "Can", "--out", str(note)]),
                   before, note, "is a file")
    store = workdir / "store.zarr"
    shutil.copytree(pusht_store_path, store)
    assert main(["import", "robomimic", str(source), "--task", "Can", "--out", str(store)]) == 0  # a store: replaced
    capsys.readouterr()
    folder = users_folder(workdir / "mine")
    before = tree(folder)
    assert_refused(capsys, main(["import", "robomimic", str(source), "--task", "Can", "--out", str(folder)]),
                   before, folder, "non-empty directory")


# -- tables and figures ------------------------------------------------------------------------
def test_leaderboard_is_never_written_over_its_results_store(workdir, capsys):
    results = results_store(workdir / "res" / "results.csv")
    before = tree(workdir / "res")
    for out, words in ((results, ("is the input",)), (workdir / "res" / "." / "results.csv", ("is the input",))):
        assert main(["leaderboard", "--results", str(results), "--out", str(out)]) == 2
        assert all(w in one_error_line(capsys) for w in words)
    other = results_store(workdir / "other" / "results.csv")  # another results store is no table either
    assert main(["leaderboard", "--results", str(results), "--out", str(other)]) == 2
    assert "is a results store" in one_error_line(capsys)
    assert tree(workdir / "res") == before


@pytest.mark.parametrize("fmt", ["csv", "md", "tex"])
def test_leaderboard_replaces_its_own_table_only(workdir, capsys, fmt):
    results = results_store(workdir / "res" / "results.csv")
    board = workdir / f"board.{fmt}"
    assert main(["leaderboard", "--results", str(results), "--format", fmt, "--out", str(board)]) == 0
    assert main(["leaderboard", "--results", str(results), "--format", fmt, "--out", str(board)]) == 0
    capsys.readouterr()
    mine = workdir / f"mine.{fmt}"
    mine.write_text("task,owner\nmy own table,me\n")
    before = tree(mine)
    assert_refused(capsys, main(["leaderboard", "--results", str(results), "--format", fmt, "--out", str(mine)]),
                   before, mine, "not a leaderboard table")
    folder = users_folder(workdir / "folder")
    before = tree(folder)
    assert_refused(capsys, main(["leaderboard", "--results", str(results), "--out", str(folder)]),
                   before, folder, "is a directory")


def test_plot_replaces_its_own_figures_only(workdir, capsys):
    results = results_store(workdir / "res" / "results.csv")
    assert main(["plot", "leaderboard", "--results", str(results), "--out", "fig"]) == 0
    assert main(["plot", "leaderboard", "--results", str(results), "--out", "fig"]) == 0  # its own: replaced
    capsys.readouterr()
    photo = workdir / "holiday.png"
    photo.write_bytes(b"\x89PNG\r\n\x1a\n a photo")
    before = tree(photo)
    assert_refused(capsys, main(["plot", "leaderboard", "--results", str(results), "--out", str(photo)]),
                   before, photo, "not a figure")
    assert not (workdir / "holiday.svg").exists()  # both claimed before either is written


def test_bench_refuses_a_foreign_output_before_measuring(workdir, capsys):
    table = workdir / "table.csv"
    table.write_text("name,value\nmine,1\n")
    before = tree(table)
    bench = ["bench", "--policies", "vita", "--calls", "2", "--train-steps", "1", "--batch-size", "2",
             "--device", "cpu"]
    assert_refused(capsys, main([*bench, "--out", str(table)]), before, table, "not a bench table")
    folder = users_folder(workdir / "folder")
    before = tree(folder)
    assert_refused(capsys, main([*bench, "--plot", str(folder)]), before, folder, "is a directory")


@pytest.mark.parametrize("fmt", ["csv", "md", "tex"])
def test_an_empty_leaderboard_can_be_written_again(workdir, fmt):
    from vita_bench.leaderboard.schema import RESULT_COLUMNS

    results = workdir / "results.csv"
    results.write_text(",".join(RESULT_COLUMNS) + "\n")  # a store without rows
    for _ in range(2):
        assert main(["leaderboard", "--results", str(results), "--format", fmt]) == 0
