"""The layout reads as the pipeline: no import circles between modules or packages, and nothing below the study
imports from it. Function-level imports count (a lazy import is still a dependency); type-only imports
under `if TYPE_CHECKING:` do not."""

from __future__ import annotations

import ast
from pathlib import Path

import selforacle

ROOT = Path(selforacle.__file__).parent


def runtime_nodes(tree: ast.AST):
    """Every node except those under `if TYPE_CHECKING:` (type-only imports run nothing)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        yield node
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and getattr(child.test, "id", getattr(child.test, "attr", None)) == "TYPE_CHECKING":
                stack.extend(child.orelse)
                continue
            stack.append(child)


def import_graph() -> dict[str, set[str]]:
    """Module -> the selforacle modules it imports anywhere in its body (package `__main__` entry points left out)."""
    modules = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in runtime_nodes(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                # `from pkg import module` depends on that module, not on everything pkg/__init__ re-exports
                submodules = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules]
                targets = submodules if len(submodules) == len(node.names) else [node.module, *submodules]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            graph[name] |= {t for t in targets if t in modules and t != name and t != "selforacle"}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def package_of(module: str) -> str:
    return ".".join(module.split(".")[:2])


def test_no_module_imports_in_a_circle():
    assert cycles(import_graph()) == []


def test_no_packages_import_in_a_circle():
    packages: dict[str, set[str]] = {}
    for module, targets in import_graph().items():
        packages.setdefault(package_of(module), set()).update(
            package_of(t) for t in targets if package_of(t) != package_of(module))
    assert cycles(packages) == []


def test_nothing_below_the_study_imports_it():
    above = ("selforacle.study", "selforacle.commands", "selforacle.cli")
    users = sorted(m for m, targets in import_graph().items()
                   if not m.startswith(above) and any(t.startswith("selforacle.study") for t in targets))
    assert users == []


def test_cycles_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def imported_modules(module: str) -> set[str]:
    """Every module `module` imports anywhere, type-only imports under `if TYPE_CHECKING:` included."""
    path = ROOT.parent / (module.replace(".", "/") + ".py")
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            found |= {node.module, *(f"{node.module}.{a.name}" for a in node.names)}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
    return found


def test_the_orchestrator_calls_the_closed_loop_step_and_the_step_does_not_reach_back():
    step, orchestrator = "selforacle.study.closed_loop", "selforacle.study.orchestrator"
    assert step in imported_modules(orchestrator)
    assert not {m for m in imported_modules(step) if m.startswith(orchestrator)}
    for module in ("selforacle.study.online", "selforacle.study.healing_bound"):  # what the step uses
        assert not {m for m in imported_modules(module) if m.startswith(orchestrator)}
