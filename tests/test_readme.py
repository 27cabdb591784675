"""The README's task table says what the registry holds."""

from pathlib import Path

from vita_bench.envs import TASKS

README = Path(__file__).resolve().parents[1] / "README.md"


def task_table_rows() -> dict[str, list[str]]:
    text = README.read_text().split("## Tasks", 1)[1]
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] in TASKS:
            rows[cells[0]] = cells
        elif rows and not line.startswith("|"):
            break
    return rows


def test_readme_task_table_matches_the_registry():
    rows = task_table_rows()
    assert sorted(rows) == sorted(TASKS)
    for name, (_, _, act, state, env_state, fps, steps, camera, image, demos) in rows.items():
        spec = TASKS[name]
        assert (int(act), int(state), int(env_state)) == (spec.action_dim, spec.state_dim, spec.env_state_dim), name
        assert abs(float(fps) - spec.fps) < 0.01 and int(steps) == spec.max_episode_steps, name
        assert (camera, image, int(demos)) == (spec.camera, "x".join(map(str, spec.image_size)), spec.paper_demos), name


def test_readme_results_columns_match_the_schema():
    from vita_bench.leaderboard.schema import EPISODE_COLUMNS, RESULT_COLUMNS

    def column_lists(text: str) -> list[str]:  # the backticked, comma-separated names, in order
        return [n.strip() for chunk in text.split("`")[1::2] if "," in chunk for n in chunk.split(",")]

    text = README.read_text().split("### Results columns", 1)[1].split("### Leaderboard", 1)[0]
    summary, episodes = text.split("results_episodes.csv`", 1)
    assert column_lists(summary) == RESULT_COLUMNS
    assert column_lists(episodes) == EPISODE_COLUMNS
