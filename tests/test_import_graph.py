"""The package's layering: no import cycle between vita_bench's subpackages and top-level modules,
and none between the modules inside a subpackage.

Read statically with ``ast``: every ``import`` counts, also those inside functions (a lazy import
hides a cycle from the interpreter, not from a reader).
"""

from __future__ import annotations

import ast
import graphlib
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "vita_bench"


def unit(module: str) -> str:
    """``vita_bench.datasets.store`` -> ``datasets``; ``vita_bench`` itself is the root unit."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "vita_bench"


def imported_modules(path: Path) -> set[str]:
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            # `from vita_bench import envs` imports the subpackage envs, `... import __version__` the root
            if node.module == "vita_bench":
                found.update(f"vita_bench.{a.name}" if (PACKAGE / a.name).exists()
                             or (PACKAGE / f"{a.name}.py").exists() else "vita_bench" for a in node.names)
            else:
                found.add(node.module)
    return {m for m in found if m.split(".")[0] == "vita_bench"}


def unit_graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        source = unit(".".join(p for p in parts if p != "__init__"))
        graph.setdefault(source, set()).update(unit(m) for m in imported_modules(path) if unit(m) != source)
    return graph


def test_no_import_cycle_between_subpackages():
    graph = unit_graph()
    assert {"datasets", "evaluation", "training", "policies", "envs", "leaderboard"} <= graph.keys()
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        raise AssertionError(f"import cycle between units: {' -> '.join(exc.args[1])}") from None
    # The layers the design relies on, lowest first.
    assert order.index("envs") < order.index("datasets") < order.index("policies") < order.index("training")
    assert order.index("training") < order.index("evaluation") < order.index("pipeline") < order.index("cli")


def test_the_check_sees_a_cycle(tmp_path, monkeypatch):
    """A lazy import inside a function is enough to be caught."""
    for name, body in (("a", "def f():\n    from vita_bench.b import x\n"), ("b", "from vita_bench.a import f\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(body)
    monkeypatch.setitem(globals(), "PACKAGE", tmp_path)
    graph = unit_graph()
    assert graph == {"a": {"b"}, "b": {"a"}}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(p for p in parts if p != "__init__")


def module_graph() -> dict[str, set[str]]:
    """Module -> the vita_bench modules it names in an import (``from pkg import mod`` names ``pkg.mod``)."""
    modules = {module_name(path): path for path in PACKAGE.rglob("*.py")}

    def known(name: str) -> str | None:  # a function or class imported from a module: that module
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        found = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(known(alias.name) for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                subs = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules]
                found.update(subs)
                if len(subs) < len(node.names):  # names defined in the module itself
                    found.add(known(node.module))
        graph[name] = {m for m in found if m is not None and m != name}
    return graph


def check_acyclic(graph: dict[str, set[str]]) -> None:
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError as exc:
        raise AssertionError(f"import cycle between modules: {' -> '.join(exc.args[1])}") from None


def test_no_import_cycle_between_modules():
    graph = module_graph()
    assert {"vita_bench.envs.registry", "vita_bench.rl.sb3.modeling", "vita_bench.cli.app"} <= graph.keys()
    check_acyclic(graph)


def test_the_module_check_sees_a_cycle_inside_a_package(tmp_path, monkeypatch):
    """Two modules of one package that import each other (one lazily) are a cycle."""
    package = tmp_path / "vita_bench" / "pkg"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("def f():\n    from vita_bench.pkg.b import g\n")
    (package / "b.py").write_text("from vita_bench.pkg import a\n\ndef g():\n    pass\n")
    monkeypatch.setitem(globals(), "PACKAGE", tmp_path / "vita_bench")
    graph = module_graph()
    assert graph["vita_bench.pkg.a"] == {"vita_bench.pkg.b"} and graph["vita_bench.pkg.b"] == {"vita_bench.pkg.a"}
    with pytest.raises(AssertionError, match="import cycle between modules"):
        check_acyclic(graph)
