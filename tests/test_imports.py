"""The package's import graph (issue 16, point 2): no import circles, counting the imports
inside functions (an import moved into a function to dodge a circle is still a circle), and
the pipeline's direction for the stages that must run alone: ``nav`` on recorded logs (no
flight, no later stage), ``kernels`` on plain arrays (nothing but ``earth``).

Read from the source with :mod:`ast`, nothing imported: a circle fails here with its modules
and the lines that close it, not as an ImportError in whichever test imports first."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "testbed"


def _modules(root: Path = PACKAGE) -> dict[str, Path]:
    """{dotted module name: file} of every module of the package under ``root``."""
    out = {}
    for f in sorted(root.rglob("*.py")):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = f
    return out


def _target(name: str, mods: dict) -> str | None:
    """The package module ``name`` is (or lies in): ``testbed.a.b.C`` -> ``testbed.a.b``."""
    while name and name not in mods:
        name = name.rpartition(".")[0]
    return name or None


@functools.cache
def import_graph(root: Path = PACKAGE) -> dict[str, dict[str, list[int]]]:
    """{module: {imported package module: [line, ...]}}, every import statement counted
    (module level, in functions, under ``if TYPE_CHECKING``), relative ones resolved (parsed
    once per session: do not change the result)."""
    mods = _modules(root)
    graph: dict[str, dict[str, list[int]]] = {m: {} for m in mods}
    for m, f in mods.items():
        package = m if f.name == "__init__.py" else m.rpartition(".")[0]
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"), str(f))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([node.module] if node.module else []))
                # `from a import b`: module a.b when there is one, else a name of a
                names = [f"{base}.{a.name}" if f"{base}.{a.name}" in mods else base for a in node.names]
            else:
                continue
            for name in names:
                t = _target(name, mods) if name.split(".")[0] == root.name else None
                if t is not None and t != m:
                    graph[m].setdefault(t, []).append(node.lineno)
    return graph


def find_cycle(graph: dict[str, dict]) -> list[str] | None:
    """One import circle [a, b, ..., a] of ``graph``, or None (depth-first, in sorted order)."""
    state: dict[str, int] = {}            # 1: on the current path, 2: done
    path: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        path.append(m)
        for t in sorted(graph.get(m, ())):
            if state.get(t) == 1:
                return path[path.index(t):] + [t]
            if t not in state and (c := visit(t)):
                return c
        path.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (c := visit(m)):
            return c
    return None


def _describe(cycle: list[str], graph) -> str:
    return " -> ".join(cycle) + "\n" + "\n".join(
        f"  {a} imports {b} at line(s) {', '.join(map(str, graph[a][b]))}" for a, b in zip(cycle, cycle[1:]))


def test_no_import_cycles():
    graph = import_graph()
    assert len(graph) > 100 and graph["testbed.cli"]          # the walk found the package
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + _describe(cycle, graph)


def test_the_cycle_finder_finds_a_function_level_cycle(tmp_path):
    """A circle closed by an import inside a function is found and named, with its lines."""
    pkg = tmp_path / "testbed"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from testbed.sub import b\n")
    (pkg / "sub" / "b.py").write_text("import math\n\n\ndef f():\n    from .c import g\n    return g\n")
    (pkg / "sub" / "c.py").write_text("from testbed import a as _a\n\ndef g():\n    pass\n")
    graph = import_graph(pkg)
    assert graph["testbed.a"] == {"testbed.sub.b": [1]}
    assert graph["testbed.sub.b"] == {"testbed.sub.c": [5]}
    cycle = find_cycle(graph)
    assert cycle == ["testbed.a", "testbed.sub.b", "testbed.sub.c", "testbed.a"]
    assert "testbed.sub.b imports testbed.sub.c at line(s) 5" in _describe(cycle, graph)
    (pkg / "sub" / "c.py").write_text("def g():\n    pass\n")
    assert find_cycle(import_graph.__wrapped__(pkg)) is None


#: What a stage may import of the package (DESIGN: a stage never imports a stage after it,
#: nav never imports flight; kernels import only earth).
ALLOWED = {
    "testbed.kernels": ("testbed.kernels", "testbed.earth"),
    "testbed.nav": ("testbed.nav", "testbed.kernels", "testbed.earth", "testbed.rotations", "testbed.errors",
                    "testbed.io.schema", "testbed.sensors"),
}


@pytest.mark.parametrize("stage", sorted(ALLOWED))
def test_a_stage_imports_no_later_stage(stage):
    graph = import_graph()
    bad = [f"{m} imports {t} (line {lines[0]})" for m, ts in sorted(graph.items())
           if m == stage or m.startswith(stage + ".")
           for t, lines in sorted(ts.items())
           if not any(t == ok or t.startswith(ok + ".") for ok in ALLOWED[stage])]
    assert not bad, "\n".join(bad)
