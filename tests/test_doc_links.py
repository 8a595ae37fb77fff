"""Every relative markdown link in the README, the changelog, docs/ and benchmarks/ names a path that exists."""

from __future__ import annotations

import re
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: The target of an inline link or image, `[text](target)` or `[text](target "title")`.
LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+[\"'][^)]*)?\s*\)")
#: Fenced code blocks and inline code spans: their brackets are examples, not links.
FENCE = re.compile(r"^(```|~~~).*?^\1", re.MULTILINE | re.DOTALL)
CODE_SPAN = re.compile(r"`[^`\n]+`")
EXTERNAL = ("http://", "https://", "mailto:")


def doc_files() -> list[Path]:
    """README.md, CHANGELOG.md, every markdown file under docs/ and the benchmark results."""
    files = [ROOT / "README.md", ROOT / "CHANGELOG.md"]
    files += sorted((ROOT / "docs").rglob("*.md")) + sorted((ROOT / "benchmarks").glob("*.md"))
    return [f for f in files if f.is_file()]


def relative_targets(text: str) -> list[str]:
    """The relative link targets of a markdown text, without their `#anchor` (external and pure anchors left out)."""
    text = CODE_SPAN.sub("", FENCE.sub("", text))
    targets = []
    for target in LINK.findall(text):
        if target.startswith("#") or target.lower().startswith(EXTERNAL):
            continue
        targets.append(target.split("#", 1)[0])
    return targets


def broken_links(text: str, folder: Path) -> list[str]:
    """The relative link targets of `text` that name no file or folder, resolved from `folder` (a leading `/`
    from the repository root)."""
    missing = []
    for target in relative_targets(text):
        path = ROOT / target.lstrip("/") if target.startswith("/") else folder / unquote(target)
        if not path.exists():
            missing.append(target)
    return missing


def test_the_check_sees_a_broken_link() -> None:
    text = (
        "See [the guide](no-such-folder/guide.md), [the README](README.md#install), [docs](docs/),"
        " ![a plot](no-such-plot.png \"title\"), [the site](https://example.org/x.md), [mail](mailto:a@b.c),"
        " [above](#usage) and `[code](not-a-link.md)`.\n\n```\n[fenced](not-a-link-either.md)\n```\n"
    )
    assert relative_targets(text) == ["no-such-folder/guide.md", "README.md", "docs/", "no-such-plot.png"]
    assert broken_links(text, ROOT) == ["no-such-folder/guide.md", "no-such-plot.png"]


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_names_an_existing_path(path: Path) -> None:
    missing = broken_links(path.read_text(encoding="utf-8"), path.parent)
    assert not missing, f"{path.relative_to(ROOT)} links paths that do not exist: {', '.join(missing)}"
