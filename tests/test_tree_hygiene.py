"""The committed tree names no folder of one machine, and benchmarks/ holds only scripts that something runs.

A result's command and provenance say where it ran with a relative path (`../shared/data/udacity-lake`) or a
placeholder (`<study folder>`), so the tree reads the same on every checkout. Every script in benchmarks/ is
either run by `benchmarks/run_all.py` (`BENCHMARKS`) or is one of its documented `ANALYSES`; a settled
experiment leaves benchmarks/ for a paragraph in docs/experiments.md.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: A folder of one machine: a home, work, mount or install tree with a named folder in it, or a nested
#: scratch folder (`/tmp/<name>/...`). A one-level scratch folder (`--out /tmp/demo`) is an ordinary shell
#: example. The lookbehind leaves relative paths and URLs alone (`runs/tmp/x/`, `host/home/x`).
MACHINE_PATH = re.compile(
    r"(?<![\w.~/-])(?:/(?:work|home|root|Users|mnt|media|srv|opt)/[\w.+-]+|/tmp/[\w.+-]+/)")

#: (file, the text that matched) -> why it may stay. Keep this short. (The paths are joined so that this
#: file does not match itself.)
ALLOWED = {
    ("docs/closed-loop.md", "/" + "tmp/ho/"):
        "a shell example: the quick study written to a scratch folder, which every Unix machine has",
}


def _checkout() -> Path:
    """The git checkout this file is in, or skip (an unpacked sdist, a copy without .git, no git)."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    try:
        top = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=30, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pytest.skip("not inside a git checkout")
    if not top or Path(top).resolve() != ROOT:
        pytest.skip("this tree is not the root of a git checkout")
    return ROOT


def _tracked_text_files(root: Path) -> list[tuple[str, str]]:
    """(path, text) of every tracked file that exists and is text (no NUL byte, valid UTF-8)."""
    names = subprocess.run(["git", "-C", str(root), "ls-files", "-z"], capture_output=True, timeout=60,
                           check=True).stdout.decode("utf-8", "surrogateescape").split("\0")
    out = []
    for name in filter(None, names):
        path = root / name
        if not path.is_file():  # deleted in the work tree, or a submodule
            continue
        data = path.read_bytes()
        if b"\0" in data[:8192]:
            continue
        try:
            out.append((name, data.decode("utf-8")))
        except UnicodeDecodeError:
            continue
    return out


def machine_paths(name: str, text: str) -> list[str]:
    """'file:line: match' for every folder of one machine in `text` that `ALLOWED` does not name."""
    hits = []
    for m in MACHINE_PATH.finditer(text):
        if (name, m.group(0)) in ALLOWED:
            continue
        hits.append(f"{name}:{text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}")
    return hits


def test_the_pattern_finds_what_it_guards_against():
    # Joined here so that this file does not match itself.
    leaks = ["--study /" + "work/keep/study", "`/" + "home/alice/data`", '"/' + "root/cache/x.pt\"",
             "(/" + "tmp/fc/q)", "/" + "mnt/data", "/" + "opt/conda/bin/python", "/" + "srv/runs"]
    for text in leaks:
        assert MACHINE_PATH.search(text), text
    fine = ["--out /" + "tmp/fresh", "../shared/data/udacity-lake", "<study folder>", "runs/tmp/x/",
            "https://example.org/" + "home/x/", "~/.cache/selforacle", "/" + "usr/bin/time -v",
            "/" + "home/<user>/"]
    for text in fine:
        assert not MACHINE_PATH.search(text), text


def test_no_tracked_file_names_a_folder_of_one_machine():
    root = _checkout()
    hits = [hit for name, text in _tracked_text_files(root) for hit in machine_paths(name, text)]
    assert not hits, ("absolute paths of one machine (use a relative path or a placeholder such as "
                      "<study folder>; or add a reason to ALLOWED):\n" + "\n".join(hits[:30]))


def _literal(tree: ast.Module, name: str):
    for node in tree.body:
        target = node.target if isinstance(node, ast.AnnAssign) else (
            node.targets[0] if isinstance(node, ast.Assign) and len(node.targets) == 1 else None)
        if isinstance(target, ast.Name) and target.id == name and node.value is not None:
            return ast.literal_eval(node.value)
    raise AssertionError(f"benchmarks/run_all.py defines no literal {name}")


def test_every_benchmark_script_is_run_or_documented():
    tree = ast.parse((ROOT / "benchmarks" / "run_all.py").read_text(encoding="utf-8"))
    run = {entry[0].removeprefix("benchmarks.") for entry in _literal(tree, "BENCHMARKS").values()}
    analyses, helpers = _literal(tree, "ANALYSES"), _literal(tree, "HELPERS")
    assert all(isinstance(why, str) and why.strip() for why in {**analyses, **helpers}.values()), \
        "each ANALYSES and HELPERS entry says what it is for"
    assert not run & set(analyses), f"both run and listed as analyses: {sorted(run & set(analyses))}"
    present = {p.stem for p in (ROOT / "benchmarks").glob("*.py")}
    stray = sorted(present - run - set(analyses) - set(helpers))
    assert not stray, (f"neither run by run_all.BENCHMARKS nor listed in run_all.ANALYSES: "
                       f"{', '.join(f'benchmarks/{s}.py' for s in stray)}. Add each to one of them, or move "
                       f"a settled experiment to docs/experiments.md and delete its script")
    missing = sorted((run | set(analyses) | set(helpers)) - present)
    assert not missing, f"run_all names scripts that do not exist: {', '.join(missing)}"
