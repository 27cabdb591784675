"""The README's task table says what the registry holds."""

from pathlib import Path

from vita_bench.envs import TASKS

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_task_table_is_what_vita_bench_tasks_prints(capsys):
    from vita_bench.cli import main

    assert main(["tasks"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()
    text = README.read_text().split("## Tasks", 1)[1]
    table = [line for line in text.split("\n\n", 2)[1].splitlines() if line.startswith("|")]
    assert table == printed and len(printed) == 2 + len(TASKS)


def test_readme_results_columns_match_the_schema():
    from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS

    def column_lists(text: str) -> list[str]:  # the backticked, comma-separated names, in order
        return [n.strip() for chunk in text.split("`")[1::2] if "," in chunk for n in chunk.split(",")]

    text = README.read_text().split("### Results columns", 1)[1].split("### Leaderboard", 1)[0]
    summary, episodes = text.split("results_episodes.csv`", 1)
    assert column_lists(summary) == RESULT_COLUMNS
    assert column_lists(episodes) == EPISODE_COLUMNS
