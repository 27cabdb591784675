"""docs/plugins.md says what a plugin author needs: the example's complete pyproject.toml (build
system included, the same bytes as the tested example's), that the contract test needs a non-zero
gradient, and that a console script of another environment does not see the plugin."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GUIDE = (ROOT / "docs" / "plugins.md").read_text()
EXAMPLE = ROOT / "docs" / "examples" / "vita-bench-mlp-policy" / "pyproject.toml"


def test_the_guide_shows_the_examples_complete_pyproject():
    blocks = re.findall(r"```toml\n(.*?)```", GUIDE, flags=re.S)
    complete = [b for b in blocks if "[build-system]" in b]
    assert complete, "docs/plugins.md shows no complete pyproject.toml"
    assert complete[0] == EXAMPLE.read_text()  # what tests/test_plugins.py installs


def test_the_guide_says_what_trips_a_plugin_author():
    assert "non-zero gradient" in GUIDE
    assert "python -m vita_bench" in GUIDE and "another virtual environment" in GUIDE
