"""Every figure the README quotes comes from what it cites: in each paragraph that links a study report or a
benchmark result, every decimal number appears in one of the files that paragraph links."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCE_LINK = re.compile(r"\]\(((?:docs/study-full|benchmarks)/[^)#\s]*)(?:#[^)]*)?\)")
DECIMAL = re.compile(r"(?<![\w.])(\d+\.\d+)(?![\w.])")


def cited_text(paragraph: str) -> str:
    """The text of the study reports and benchmark results a paragraph links (a folder: its report.md)."""
    texts = []
    for link in SOURCE_LINK.findall(paragraph):
        path = ROOT / link
        assert path.exists(), f"README links {link}, which does not exist"
        if path.is_dir():  # a study folder's report, a folder's index; a folder of scripts holds no figures
            path = next((path / n for n in ("report.md", "README.md") if (path / n).is_file()), None)
            if path is None:
                continue
        texts.append(path.read_text(encoding="utf-8"))
    return "\n".join(texts)


def quoted_figures(paragraph: str) -> list[str]:
    """The decimal numbers of a paragraph's prose (link targets left out)."""
    return DECIMAL.findall(re.sub(r"\]\([^)]*\)", "]", paragraph))


def sourced_paragraphs() -> list[str]:
    return [p for p in (ROOT / "README.md").read_text(encoding="utf-8").split("\n\n") if SOURCE_LINK.search(p)]


@pytest.mark.parametrize("paragraph", sourced_paragraphs(), ids=lambda p: p.strip()[:40])
def test_every_quoted_figure_is_in_a_cited_file(paragraph: str) -> None:
    text = cited_text(paragraph)
    missing = [n for n in quoted_figures(paragraph) if n not in text]
    assert not missing, f"figures {missing} are in none of the files this paragraph cites"


def test_the_check_sees_a_figure_that_is_not_there() -> None:
    paragraph = "AUC-PRC 0.123456 ([results](benchmarks/results.md))"
    assert quoted_figures(paragraph) == ["0.123456"]
    assert "0.123456" not in cited_text(paragraph)
