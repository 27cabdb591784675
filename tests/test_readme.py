"""The README and docs/ say what the code does: the task table, the results columns, the README's
length and its links to the docs."""

import re
from pathlib import Path

from vita_bench.envs import TASKS

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DATA_FORMATS = ROOT / "docs" / "data-formats.md"
MAX_README_LINES = 300
"""A newcomer reads the README in ten minutes; everything else lives in docs/."""


def test_readme_task_table_is_what_vita_bench_tasks_prints(capsys):
    from vita_bench.cli import main

    assert main(["tasks"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    text = README.read_text().split("## Tasks", 1)[1]
    table = [line for line in text.split("\n\n", 2)[1].splitlines() if line.startswith("|")]
    assert table == printed and len(printed) == 2 + len(TASKS)


def test_results_columns_in_the_docs_match_the_schema():
    from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS

    def column_lists(text: str) -> list[str]:  # the backticked, comma-separated names, in order
        return [n.strip() for chunk in text.split("`")[1::2] if "," in chunk for n in chunk.split(",")]

    text = DATA_FORMATS.read_text().split("## Results columns", 1)[1].split("## Leaderboard", 1)[0]
    summary, episodes = text.split("results_episodes.csv`", 1)
    assert column_lists(summary) == RESULT_COLUMNS
    assert column_lists(episodes) == EPISODE_COLUMNS


def test_readme_is_at_most_300_lines():
    lines = README.read_text().splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines; move detail to docs/"


def test_readme_keeps_its_sections():
    headings = [line for line in README.read_text().splitlines() if line.startswith("## ")]
    for wanted in ("## Set-up: two commands", "## A first result in under two minutes", "## Command line",
                   "## Tasks", "## Policies", "## Adding your own policy", "## Results", "## Layout"):
        assert wanted in headings


def test_every_relative_link_in_readme_and_docs_names_a_file_and_heading():
    def anchors(path: Path) -> set[str]:  # GitHub's heading slugs
        slugs = set()
        for line in path.read_text().splitlines():
            if line.startswith("#"):
                title = line.lstrip("#").strip().lower()
                slugs.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
        return slugs

    pages = [README, *sorted((ROOT / "docs").rglob("*.md"))]
    checked = 0
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if "://" in target:
                continue
            name, _, anchor = target.partition("#")
            path = (page.parent / name).resolve() if name else page
            assert path.exists(), f"{page.relative_to(ROOT)} links to missing {target}"
            if anchor and path.is_file():
                assert anchor in anchors(path), f"{page.relative_to(ROOT)} links to missing heading {target}"
            checked += 1
    assert checked > 20
