"""Imports run one way: no cycle among fieldkit's modules, no import from a floor above, light modules stay light.

The graph is read from the source with ``ast``, so it includes the imports
inside functions (which a cycle check at import time would miss) and those in
``if TYPE_CHECKING:`` blocks: a type-only import that closes a loop is still
a loop (the shared piece belongs one floor down).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "fieldkit"


def _modules() -> dict[str, Path]:
    mods = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        mods[".".join(parts)] = path
    return mods


#: The floors of the package, lowest first: a module imports only from its own floor or one below.
#: ``fieldkit`` is the package's own ``__init__`` (``__version__``).
FLOORS: dict[str, int] = {
    **dict.fromkeys(("fieldkit", "errors", "constants", "jsonutil", "safe_text", "lazy", "inputs", "validate",
                     "atomic", "config", "cachedir"), 0),
    **dict.fromkeys(("model", "compile", "recording", "results"), 1),
    **dict.fromkeys(("control", "io", "metrics", "sysid"), 2),
    "sim": 3,
    **dict.fromkeys(("replay", "study", "viz"), 4),
    "report": 5,
    **dict.fromkeys(("demo", "catalog"), 6),
    **dict.fromkeys(("cli", "__main__"), 7),
}


def _imports(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement, at any depth: inside functions and ``if TYPE_CHECKING:`` blocks too."""
    return [node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))]


def _targets(module: str, node: ast.Import | ast.ImportFrom, mods: dict[str, Path]) -> set[str]:
    """The fieldkit modules an import statement runs (``from pkg import sub`` -> ``pkg.sub``)."""
    if isinstance(node, ast.Import):
        return {a.name for a in node.names if a.name in mods}
    if node.level:
        base = module.split(".")
        if mods[module].name != "__init__.py":
            base.pop()
        base = base[:len(base) - node.level + 1]
        name = ".".join(base + ([node.module] if node.module else []))
    else:
        name = node.module or ""
    out = set()
    for alias in node.names:
        sub = f"{name}.{alias.name}"
        out.add(sub if sub in mods else name)
    return out & mods.keys()


def import_graph() -> dict[str, set[str]]:
    """module -> the fieldkit modules it imports (its own package's ``__init__`` aside)."""
    mods = _modules()
    graph = {}
    for module, path in mods.items():
        tree = ast.parse(path.read_text(), filename=str(path))
        graph[module] = {t for node in _imports(tree) for t in _targets(module, node, mods)} - {module}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a path ``[a, b, ..., a]``, or None (iterative depth-first search)."""
    state: dict[str, int] = {}  # 1 on the stack, 2 done
    for root in sorted(graph):
        if root in state:
            continue
        stack = [(root, iter(sorted(graph[root])))]
        path = [root]
        state[root] = 1
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                path.pop()
                state[node] = 2
            elif state.get(child) == 1:
                return path[path.index(child):] + [child]
            elif child not in state:
                state[child] = 1
                path.append(child)
                stack.append((child, iter(sorted(graph[child]))))
    return None


def floor_of(module: str) -> int:
    """The floor of ``module``: that of its top-level subpackage (or module) in :data:`FLOORS`."""
    parts = module.split(".")
    return FLOORS[parts[1] if len(parts) > 1 else parts[0]]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    """Every edge ``a -> b`` with ``b`` on a floor above ``a``'s."""
    return sorted(f"{a} -> {b}" for a, targets in graph.items() for b in targets if floor_of(b) > floor_of(a))


def test_graph_reader_sees_imports_inside_functions_and_type_checking_blocks() -> None:
    tree = ast.parse("def f():\n    from fieldkit.io import layout\n"
                     "if TYPE_CHECKING:\n    from fieldkit.recording.recording import Recording\n")
    mods = _modules()
    got = {t for node in _imports(tree) for t in _targets("fieldkit.recording.align", node, mods)}
    assert got == {"fieldkit.io.layout", "fieldkit.recording.recording"}


def test_floor_check_reports_an_import_from_above() -> None:
    graph = {"fieldkit.config": {"fieldkit.atomic.store"}, "fieldkit.atomic.store": {"fieldkit.io.owner"},
             "fieldkit.io.owner": {"fieldkit.errors"}, "fieldkit.errors": set()}
    assert upward_imports(graph) == ["fieldkit.atomic.store -> fieldkit.io.owner"]


def test_find_cycle_reports_the_loop() -> None:
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_package_imports_have_no_cycle() -> None:
    graph = import_graph()
    assert len(graph) > 50 and "fieldkit.io.readers.raw" in graph["fieldkit.io.readers"]
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_every_package_has_a_floor_and_no_module_imports_from_above() -> None:
    graph = import_graph()
    unplaced = sorted({m.split(".")[1] for m in graph if "." in m} - FLOORS.keys())
    assert not unplaced, f"give these a floor in FLOORS: {unplaced}"
    assert upward_imports(graph) == []
    # the shared type sits below every wing that hands it around
    for wing in ("io", "sim", "metrics", "sysid", "replay"):
        assert floor_of(f"fieldkit.{wing}") > floor_of("fieldkit.recording")
    assert floor_of("fieldkit.atomic") == floor_of("fieldkit.config") == 0


def test_cli_imports_no_heavy_library() -> None:
    """``fieldkit --help`` stays instant: the commands import numpy, pandas, casadi ... only when they run."""
    heavy = ("numpy", "pandas", "casadi", "osqp", "scipy", "rerun", "matplotlib", "rosbags", "mcap", "dask")
    code = f"import sys, fieldkit.cli; print(sorted(m for m in {heavy!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("module", ["fieldkit.io.layout", "fieldkit.io.readers.raw", "fieldkit.recording.findings",
                                    "fieldkit.io.decode"])
def test_light_modules_do_not_import_pandas(module: str) -> None:
    """The layout constants and the byte readers work without pandas (or the writers) loaded."""
    code = (f"import sys, importlib; importlib.import_module({module!r}); "
            "print(sorted(m for m in ('pandas', 'fieldkit.io.writers', 'fieldkit.recording.recording') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_package_names_still_resolve() -> None:
    from fieldkit.io import STATE_COLUMNS, Finding, Recording, open_recording, write_recording
    from fieldkit.recording.recording import Finding as RecordingFinding

    assert Finding is RecordingFinding and STATE_COLUMNS[0] == "x"
    assert callable(open_recording) and callable(write_recording) and Recording.__name__ == "Recording"
    with pytest.raises(AttributeError):
        import fieldkit.io

        _ = fieldkit.io.no_such_name
