"""The orchestrator, the CLI and the online path ask a kind's declarations (`Monitor.trained_on`, `ranked`, ...,
`selforacle.study.kinds.study_kind`), never its name, and call declared interfaces instead of probing for
capabilities: no comparison with a registered kind's name, no `hasattr`."""

from __future__ import annotations

import ast
from pathlib import Path

import selforacle

ROOT = Path(selforacle.__file__).parent
#: The modules checked: the study, the commands, the CLI and the online path (the runner that steps it, the offline
#: scoring that must agree with it, and the bridge).
ONLINE_PATH = ("oracle.py", "control.py", "healing.py", "alarms.py", "threshold.py", "filters.py", "sim/runner.py",
               "monitors/pipeline.py", "monitors/onnx_scoring.py", "monitors/streams.py", "monitors/calibration.py")
#: (file relative to src/selforacle, a snippet of the offending line) -> why it must stay. Keep it near empty.
ALLOWED: dict[tuple[str, str], str] = {}
COMPARISONS = (ast.Eq, ast.NotEq, ast.In, ast.NotIn)


def checked_files() -> list[Path]:
    """Every module of the study, the commands, the CLI and the online path."""
    files = [*sorted((ROOT / "study").rglob("*.py")), *sorted((ROOT / "commands").rglob("*.py")),
             *sorted((ROOT / "bridge").rglob("*.py")), ROOT / "cli.py"]
    return files + [ROOT / name for name in ONLINE_PATH]


def kind_names() -> set[str]:
    """Every registered monitor kind and every study kind derived from them (trend variants, combo)."""
    from selforacle.monitors.registry import kinds, study_kinds
    from selforacle.study.kinds import derived_kinds

    return {*kinds(), *study_kinds(), *derived_kinds()}


def _literals(node: ast.AST) -> list[str]:
    """The string literals of an operand: itself, or the elements of a tuple, list or set display."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return [s for e in node.elts for s in _literals(e)]
    return []


def offences(source: str, names: set[str]) -> list[tuple[int, str]]:
    """(line, what) for each comparison with a kind's name (==, !=, in, not in, a `case`) and each `hasattr` call."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Compare) and any(isinstance(op, COMPARISONS) for op in node.ops):
            hits = sorted({s for operand in (node.left, *node.comparators) for s in _literals(operand)} & names)
            found += [(node.lineno, f"compares with kind name {h!r}") for h in hits]
        elif isinstance(node, ast.MatchValue) and set(_literals(node.value)) & names:
            found.append((node.lineno, f"matches kind name {_literals(node.value)[0]!r}"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "hasattr":
            found.append((node.lineno, "calls hasattr"))
    return sorted(found)


def allowed(rel: str, line: str) -> bool:
    return any(rel == f and snippet in line for f, snippet in ALLOWED)


def test_no_kind_name_comparisons_or_hasattr_in_the_study_the_cli_and_the_online_path():
    names = kind_names()
    bad = []
    for path in checked_files():
        rel = str(path.relative_to(ROOT))
        lines = path.read_text().splitlines()
        bad += [f"{rel}:{n}: {what}: {lines[n - 1].strip()}" for n, what in offences(path.read_text(), names)
                if not allowed(rel, lines[n - 1])]
    assert bad == []


def test_every_allowed_entry_still_matches_a_line():
    for (rel, snippet), reason in ALLOWED.items():
        assert reason and snippet in (ROOT / rel).read_text(), (rel, snippet)


def test_the_check_finds_a_planted_kind_name_and_hasattr():
    source = ('if kind == "sae":\n    pass\nif "lstm" != k or k in ("cae", "other"):\n    pass\n'
              'ok = hasattr(x, "y")\nmatch kind:\n    case "vae":\n        pass\n')
    assert offences(source, {"sae", "lstm", "cae", "vae"}) == [
        (1, "compares with kind name 'sae'"), (3, "compares with kind name 'cae'"),
        (3, "compares with kind name 'lstm'"), (5, "calls hasattr"), (7, "matches kind name 'vae'")]


def test_the_check_leaves_names_outside_comparisons_and_constants_alone():
    source = ('PARAMS = {"sae": 1}\nDEFAULT = ("sae", "lstm")\nif kind == COMBO or kind == "other":\n    pass\n'
              'make("sae")\n')
    assert offences(source, {"sae", "lstm"}) == []


def test_the_checked_files_exist():
    assert all(p.is_file() for p in checked_files()) and len(checked_files()) > 10


def test_the_study_reads_what_each_kind_declares():
    """The records the orchestrator asks: the same kinds fitted, scored and ranked as when it went by name."""
    from selforacle.monitors.registry import REGISTRY, kinds, spec
    from selforacle.study.kinds import (
        FIT_DERIVED,
        FIT_LABELLED_RUNS,
        FIT_NOMINAL,
        FIT_PER_DRIVING_MODEL,
        study_kind,
        trend_bases,
    )

    for kind in kinds():
        assert spec(kind).white_box == spec(kind).load().watches_driving_model, kind
    assert study_kind("forecaster").fit == FIT_LABELLED_RUNS and not study_kind("forecaster").scores_frames
    assert study_kind("mcdropout").fit == FIT_PER_DRIVING_MODEL and study_kind("mcdropout").scores_frames
    assert study_kind("sae").fit == FIT_NOMINAL and study_kind("sae").side_cameras
    assert not study_kind("lstm").side_cameras and study_kind("lstm-trend").fit == FIT_DERIVED
    assert [k for k in REGISTRY if not study_kind(k).ranked] == ["deeproad"]
    assert "deeproad" not in trend_bases() and {"lstm", "attention-derivative"} <= set(trend_bases())


def test_each_study_kind_has_its_family_and_derived_kinds_come_after_their_parts():
    from selforacle.study import families
    from selforacle.study.families import closes_the_loop, family_of
    from selforacle.study.kinds import COMBO_PARTS, study_kind

    expected = {"sae": families.Framed, "lstm": families.Framed, "mcdropout": families.PerDrivingModel,
                "forecaster": families.CrossFitted, "lstm-trend": families.Trend, "combo": families.Combination}
    assert {k: type(family_of(k)) for k in expected} == expected
    assert family_of("combo").parts("combo") == COMBO_PARTS
    assert family_of("lstm-trend").parts("lstm-trend") == ("lstm",)
    for part in COMBO_PARTS:  # a derived kind is fitted and scored after each kind it is computed from
        assert family_of(part).stage < family_of("combo").stage
        assert family_of(family_of(part).parts(part)[0]).stage < family_of(part).stage
    scored = [k for k in expected if family_of(k).scores_frames]
    assert scored == [k for k in expected if study_kind(k).scores_frames] == ["sae", "lstm", "mcdropout"]
    assert all(closes_the_loop(k) for k in expected)


def test_a_derived_kind_without_its_parts_is_not_fitted():
    from selforacle.study.families import family_of

    assert family_of("lstm-trend").fitted(None, "lstm-trend", {}) is None
    assert family_of("combo").fitted(None, "combo", {"lstm-trend": object()}) is None


def test_the_orchestrator_runs_its_steps_over_the_families():
    """No branch on how a kind is fitted, and no type test of a monitor: each step calls the kind's family."""
    source = (ROOT / "study" / "orchestrator.py").read_text()
    assert "FIT_" not in source and "isinstance(" not in source
    assert "family_of(" in source
