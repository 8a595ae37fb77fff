"""report/report.html: the Markdown report as one self-contained HTML page (Jinja2 template, plots embedded).

The page is made from the same text as report.md, so it holds every section, table and plot of it: the Markdown
is read into blocks (headings, tables, figures with their caption line, lists, paragraphs, `<details>` sections)
that the template `templates/report.html.j2` lays out; the list right under the title is the summary, shown before
the contents; each figure is embedded as a data URI of its SVG (its PNG when no SVG is beside it).
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass, field
from pathlib import Path

from jinja2 import Environment, PackageLoader, select_autoescape
from markupsafe import Markup

IMAGE = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)]+)\)$")
CAPTION = re.compile(r"^\*(?P<text>[^*].*[^*])\*$")
SUMMARY = re.compile(r"^<summary>(?P<text>.*)</summary>$")
NUMERIC = re.compile(r"^(n\.a\.|n/a|[-+]?[\d,]*\.?\d+(e[-+]?\d+)?%?( \[[^\]]*\])?|\d+/\d+)$")
INLINE = re.compile(r"\*\*(?P<strong>[^*]+)\*\*|`(?P<code>[^`]+)`|\*(?P<em>[^*\s][^*]*)\*")


@dataclass
class Block:
    """One block of the page: kind heading (level, text), table (head, rows), figure (alt, src, caption), list
    (items), summary (items: the list under the title), details (text: its summary line), end-details,
    paragraph (text)."""

    kind: str
    text: str = ""
    level: int = 0
    head: list[str] = field(default_factory=list)
    rows: list[list[str]] = field(default_factory=list)
    items: list[str] = field(default_factory=list)
    src: str = ""
    anchor: str = ""
    caption: str = ""


def inline(text: str) -> Markup:
    """Markdown inline markup of the report (**bold**, `code`, *emphasis*) as escaped HTML."""
    out, pos = [], 0
    for m in INLINE.finditer(text):
        out.append(html.escape(text[pos:m.start()]))
        tag = next(k for k in ("strong", "code", "em") if m.group(k) is not None)
        out.append(f"<{tag}>{html.escape(m.group(tag))}</{tag}>")
        pos = m.end()
    out.append(html.escape(text[pos:]))
    return Markup("".join(out))


def numeric(cell: str) -> bool:
    """Whether a table cell is a number (a count, a rate, an AUC with its interval, n.a.): right-aligned."""
    return bool(NUMERIC.match(cell.strip()))


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().removeprefix("|").removesuffix("|").split("|")]


def _anchor(text: str, used: set[str]) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"
    name, i = base, 1
    while name in used:
        i += 1
        name = f"{base}-{i}"
    used.add(name)
    return name


def parse_markdown(text: str) -> list[Block]:
    """The report's Markdown as blocks (the subset the report writes: ATX headings, pipe tables, images alone on
    a line, '- ' lists, paragraphs)."""
    blocks: list[Block] = []
    lines, i, used = text.splitlines(), 0, set()
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            i += 1
        elif m := re.match(r"^(#{1,6}) (.*)$", line):
            blocks.append(Block("heading", text=m.group(2), level=len(m.group(1)), anchor=_anchor(m.group(2), used)))
            i += 1
        elif line.startswith("|"):
            table = []
            while i < len(lines) and lines[i].startswith("|"):
                table.append(lines[i])
                i += 1
            body = [_cells(r) for r in table[2:]] if len(table) > 1 and set(table[1]) <= set("|-: ") else \
                [_cells(r) for r in table[1:]]
            blocks.append(Block("table", head=_cells(table[0]), rows=body))
        elif m := IMAGE.match(line.strip()):
            caption = CAPTION.match(lines[i + 1].strip()) if i + 1 < len(lines) else None
            blocks.append(Block("figure", text=m.group("alt"), src=m.group("src"),
                                caption=caption.group("text") if caption else m.group("alt")))
            i += 2 if caption else 1
        elif line.strip() == "<details>":
            summary = SUMMARY.match(lines[i + 1].strip()) if i + 1 < len(lines) else None
            blocks.append(Block("details", text=summary.group("text") if summary else "Details"))
            i += 2 if summary else 1
        elif line.strip() == "</details>":
            blocks.append(Block("end-details"))
            i += 1
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(lines[i][2:])
                i += 1
                while i < len(lines) and lines[i].startswith("  ") and lines[i].strip():
                    items[-1] += " " + lines[i].strip()
                    i += 1
            blocks.append(Block("list", items=items))
        else:
            para = [line]
            i += 1
            while i < len(lines) and lines[i].strip() and not re.match(r"^(#|\||- |!\[|</?details>)", lines[i]):
                para.append(lines[i].rstrip())
                i += 1
            blocks.append(Block("paragraph", text=" ".join(para)))
    return blocks


def data_uri(report_dir: Path, src: str) -> str:
    """A figure of the report as a data URI: its SVG twin when there is one, else the file itself."""
    path = report_dir / src
    svg = path.with_suffix(".svg")
    if svg.is_file():
        return "data:image/svg+xml;base64," + base64.b64encode(svg.read_bytes()).decode("ascii")
    mime = "image/png" if path.suffix.lower() == ".png" else "application/octet-stream"
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def render_html(markdown: str, report_dir: Path) -> str:
    """The HTML page of a Markdown report whose figures lie in `report_dir`."""
    env = Environment(loader=PackageLoader("selforacle.report", "templates"), autoescape=select_autoescape())
    env.filters["inline"] = inline
    env.tests["numeric"] = numeric
    blocks = parse_markdown(markdown)
    for b in blocks:
        if b.kind == "figure":
            b.src = data_uri(report_dir, b.src)
    title = next((b.text for b in blocks if b.kind == "heading" and b.level == 1), "SelfOracle study report")
    toc = [b for b in blocks if b.kind == "heading" and b.level == 2]
    first = next((i for i, b in enumerate(blocks) if b.kind == "heading" and b.level == 1), None)
    toc_after = first
    if first is not None and first + 1 < len(blocks) and blocks[first + 1].kind == "list":
        blocks[first + 1].kind = "summary"
        toc_after = first + 1
    return env.get_template("report.html.j2").render(title=title, blocks=blocks, toc=toc, toc_after=toc_after)
