"""The product speaks of itself: no work history (a numbered issue or work session) in the source, the report's
templates, the docs or the README. What made a result belongs in its provenance; history belongs in git."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The words, joined here so that this file does not match itself.
WORDS = "|".join(("iss" + "ue", "sess" + "ion"))
HISTORY = re.compile(r"\b(" + WORDS + r")[ -]?[0-9]+", re.IGNORECASE)
#: Where the product speaks: the package (code, docstrings, CLI help, templates), docs/ and the README.
PLACES = ("src", "docs", "README.md", "CHANGELOG.md", "benchmarks")
SUFFIXES = {".py", ".md", ".j2", ".html", ".txt", ".toml", ".cfg", ".csv", ".json"}


def _files() -> list[Path]:
    out = []
    for place in PLACES:
        path = ROOT / place
        out += [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.suffix in SUFFIXES)
    return out


def test_the_pattern_finds_what_it_guards_against():
    for text in ("see Iss" + "ue 12", "sess" + "ion-9's run", "ISS" + "UE12"):
        assert HISTORY.search(text)
    for text in ("an issue with 3 runs", "session state", "tissue 5", "the 2026-12-17-b study"):
        assert not HISTORY.search(text)


@pytest.mark.parametrize("path", _files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_work_history_in_the_product(path):
    text = path.read_text(encoding="utf-8", errors="replace")
    hits = [f"line {text.count(chr(10), 0, m.start()) + 1}: {m.group(0)}" for m in HISTORY.finditer(text)]
    assert not hits, f"{path.relative_to(ROOT)}: {'; '.join(hits[:5])}"


def test_the_help_of_every_command_speaks_of_the_product():
    from click.testing import CliRunner

    from selforacle.cli import main

    runner = CliRunner()
    seen = []
    for name in main.list_commands(None):
        command = main.get_command(None, name)
        groups = [(name, command)]
        for path, cmd in groups:
            result = runner.invoke(main, [*path.split(), "--help"])
            assert result.exit_code == 0, path
            assert not HISTORY.search(result.output), (path, result.output)
            seen.append(path)
            for sub in getattr(cmd, "list_commands", lambda ctx: [])(None):
                groups.append((f"{path} {sub}", cmd.get_command(None, sub)))
    assert len(seen) > 10
    kinds = runner.invoke(main, ["monitor", "kinds"])
    assert kinds.exit_code == 0 and not HISTORY.search(kinds.output)
