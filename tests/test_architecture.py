"""The layout reads as the pipeline: no import circles between modules or packages, and nothing below the study
imports from it. Function-level imports count (a lazy import is still a dependency); type-only imports
under `if TYPE_CHECKING:` do not."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import selforacle

ROOT = Path(selforacle.__file__).parent
REPO = Path(__file__).resolve().parent.parent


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


def module_paths() -> dict[str, Path]:
    """Every selforacle module by dotted name (a package by its `__init__`; `__main__` entry points left out)."""
    modules = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        if parts[-1] == "__main__":
            continue
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def import_targets(node: ast.AST, modules: dict[str, Path]) -> list[str]:
    """The selforacle modules one import statement depends on ([] for any other node)."""
    if isinstance(node, ast.ImportFrom) and node.module:
        # `from pkg import module` depends on that module, not on everything pkg/__init__ re-exports
        submodules = [f"{node.module}.{a.name}" for a in node.names if f"{node.module}.{a.name}" in modules]
        targets = submodules if len(submodules) == len(node.names) else [node.module, *submodules]
    elif isinstance(node, ast.Import):
        targets = [a.name for a in node.names]
    else:
        return []
    return [t for t in targets if t in modules]


def import_graph() -> dict[str, set[str]]:
    """Module -> the selforacle modules it imports anywhere in its body (package `__main__` entry points left out)."""
    modules = module_paths()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in runtime_nodes(ast.parse(path.read_text())):
            graph[name] |= {t for t in import_targets(node, modules) if t != name and t != "selforacle"}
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


def closure(graph: dict[str, set[str]], start: str) -> set[str]:
    """Every module reachable from `start` in `graph` (`start` left out unless a circle leads back to it)."""
    seen: set[str] = set()
    stack = [start]
    while stack:
        for target in graph.get(stack.pop(), ()):
            if target not in seen:
                seen.add(target)
                stack.append(target)
    return seen


def module_level_nodes(tree: ast.Module):
    """The nodes that run when the module is imported: module-level statements, class bodies and module-level
    if/try/with blocks; function bodies and `if TYPE_CHECKING:` blocks run later or never."""
    stack: list[ast.AST] = list(tree.body)
    while stack:
        node = stack.pop()
        yield node
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        if isinstance(node, ast.If) and getattr(node.test, "id", getattr(node.test, "attr", None)) == "TYPE_CHECKING":
            stack.extend(node.orelse)
            continue
        stack.extend(child for child in ast.iter_child_nodes(node) if isinstance(child, ast.stmt | ast.excepthandler))


def packages_above(module: str) -> list[str]:
    """The packages Python imports before `module`: a.b.c -> a, a.b."""
    parts = module.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts))]


def eager_graph() -> dict[str, set[str]]:
    """Module -> the selforacle modules that importing it runs at once: its module-level imports and the
    packages above each of them (importing a.b.c runs a/__init__ and a/b/__init__ first)."""
    modules = module_paths()
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for name, path in modules.items():
        for node in module_level_nodes(ast.parse(path.read_text())):
            for target in import_targets(node, modules):
                graph[name] |= {t for t in (*packages_above(target), target) if t in modules and t != name}
    return graph


SIM = "selforacle.sim"


def beyond_the_simulator(loaded: set[str], leaves: set[str]) -> list[str]:
    """What a simulator import may not load: anything but simulator modules, the root package `selforacle` and
    leaf modules (those that import no other selforacle module at all, even lazily: errors, version, ...)."""
    return sorted(m for m in loaded
                  if m != SIM and not m.startswith(SIM + ".") and m != "selforacle" and m not in leaves)


def test_importing_the_simulator_loads_nothing_above_it():
    """`import selforacle.sim` (and so the route map's `selforacle.sim.tracks`) runs no control step, oracle,
    healing or monitor code: the runner and the agents load on first use (`selforacle.sim.__getattr__`)."""
    leaves = {m for m, targets in import_graph().items() if not targets}
    eager = eager_graph()
    for module in (SIM, f"{SIM}.tracks"):
        run = {module, *packages_above(module)}
        assert beyond_the_simulator(run.union(*(closure(eager, m) for m in run)), leaves) == []


def test_importing_the_simulator_loads_nothing_above_it_at_run_time():
    code = "import sys, selforacle.sim; print(' '.join(m for m in sys.modules if m.startswith('selforacle')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    leaves = {m for m, targets in import_graph().items() if not targets}
    assert beyond_the_simulator(set(out.stdout.split()), leaves) == []


def test_the_simulator_never_reaches_the_monitors():
    """Not even lazily: the forecaster's route map (a monitor) reads the simulator's tracks."""
    graph = import_graph()
    sim = [m for m in graph if m == SIM or m.startswith(SIM + ".")]
    reached = set().union(*(closure(graph, m) for m in sim))
    assert sorted(m for m in reached if m.startswith(("selforacle.monitors", "selforacle.evaluation"))) == []


def test_the_labels_import_numpy_pandas_and_the_standard_library_only():
    top = {name.split(".")[0] for name in imported_modules("selforacle.labels")}
    assert top - {"numpy", "pandas"} - set(sys.stdlib_module_names) == set()


FORECASTER = "selforacle.monitors.forecaster"
#: Files outside the forecaster package that may import its modules past its `__init__`, each with the reason.
#: None does: its interface exports all that the rest of the code, the tests and the benchmarks use.
PAST_THE_INTERFACE_ALLOWED: dict[str, str] = {}


def past_the_interface(source: str, submodules: set[str]) -> list[str]:
    """The imports in `source` that reach a module of the forecaster package instead of its `__init__`."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith(FORECASTER + "."):
                found.append(node.module)
            elif node.module == FORECASTER:
                found += [f"{FORECASTER}.{a.name}" for a in node.names if a.name in submodules]
        elif isinstance(node, ast.Import):
            found += [a.name for a in node.names if a.name.startswith(FORECASTER + ".")]
    return found


def forecaster_submodules() -> set[str]:
    return {p.stem for p in (ROOT / "monitors" / "forecaster").glob("*.py") if p.stem != "__init__"}


def test_only_the_forecaster_package_imports_its_modules():
    package = ROOT / "monitors" / "forecaster"
    files = {f"src/{p.relative_to(ROOT.parent)}": p for p in ROOT.rglob("*.py") if package not in p.parents}
    files |= {str(p.relative_to(REPO)): p for folder in ("tests", "benchmarks", "examples")
              for p in (REPO / folder).rglob("*.py")}
    submodules = forecaster_submodules()
    assert submodules >= {"model", "features", "trees", "route", "crossfit"}
    offenders = {name: found for name, p in files.items() if (found := past_the_interface(p.read_text(), submodules))}
    assert {f: v for f, v in offenders.items() if f not in PAST_THE_INTERFACE_ALLOWED} == {}


def test_past_the_interface_finds_what_it_guards_against():
    submodules = {"model", "trees"}
    assert past_the_interface("from selforacle.monitors.forecaster import Forecaster, folds", submodules) == []
    assert past_the_interface("from selforacle.monitors.forecaster.trees import TreeArrays", submodules) == [
        f"{FORECASTER}.trees"]
    assert past_the_interface("from selforacle.monitors.forecaster import model", submodules) == [
        f"{FORECASTER}.model"]
    assert past_the_interface("def f():\n    import selforacle.monitors.forecaster.model\n", submodules) == [
        f"{FORECASTER}.model"]


def test_the_forecaster_package_is_below_the_study_and_the_evaluation():
    graph = import_graph()
    reached = closure(graph, FORECASTER)
    assert {f"{FORECASTER}.{m}" for m in forecaster_submodules()} <= reached
    above = ("selforacle.study", "selforacle.commands", "selforacle.cli", "selforacle.evaluation", "selforacle.report")
    assert sorted(m for m in reached if m.startswith(above)) == []
    assert FORECASTER in graph["selforacle.study.forecasting"]


def test_no_sql_outside_the_results_store():
    """evaluation/store.py alone knows the schema: the package and the benchmarks read through its API."""
    import re

    repo = Path(selforacle.__file__).resolve().parents[2]
    sql = re.compile(r"\b(SELECT|INSERT INTO|CREATE TABLE)\b.*\b(FROM|VALUES|\()|sqlite3\.connect\(")
    offenders = [f"{p.relative_to(repo)}:{n}" for root in ("src/selforacle", "benchmarks")
                 for p in sorted((repo / root).rglob("*.py")) if p.name != "store.py" or p.parent.name != "evaluation"
                 for n, line in enumerate(p.read_text().splitlines(), 1) if sql.search(line)]
    assert offenders == []
    assert sql.search('self._db.execute("SELECT value FROM meta")') and sql.search("sqlite3.connect(path)")
