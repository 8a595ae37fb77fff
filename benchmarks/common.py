"""Helpers shared by the benchmark scripts: machine description and writing a results section."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
#: Where results-*.md go; `run_all --quick` points it at a scratch folder so recorded figures stay as they are.
RESULTS_ENV = "SELFORACLE_BENCH_RESULTS"


def results_path(name: str) -> Path:
    """benchmarks/results-<name>.md, or the same name under $SELFORACLE_BENCH_RESULTS when that is set."""
    return Path(os.environ.get(RESULTS_ENV) or HERE) / f"results-{name}.md"


def commit() -> str:
    """The checkout's short git commit, with "+changes" when tracked files differ from it ("unknown" outside git)."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(HERE), *args], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()

    try:
        head = git("rev-parse", "--short", "HEAD")
        return head + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def machine() -> str:
    """What made a result: the machine, torch, selforacle's version and commit, and the date."""
    from selforacle.version import __version__

    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, torch {torch.__version__}, "
            f"selforacle {__version__} (commit {commit()}), {_dt.date.today().isoformat()}")


def write_results(name: str, title: str, command: str, body: str) -> Path:
    """Write benchmarks/results-<name>.md (atomically) with the command that produced it."""
    from selforacle.fileio import atomic_write_text

    path = results_path(name)
    text = f"# {title}\n\nMeasured on: {machine()}\n\nCommand: `{command}`\n\n{body.strip()}\n"
    atomic_write_text(path, text)
    return path


def table_body(intro: str, head: list[str] | tuple[str, ...], rows: list) -> str:
    """`intro`, a blank line, then the markdown table of `rows` (each cell as text) under `head`."""
    from selforacle.report.tables import markdown_rows

    return intro.strip() + "\n\n" + "\n".join(markdown_rows(list(head), [[str(v) for v in row] for row in rows]))


def publish(name: str, title: str, command: str, intro: str, head: list[str] | tuple[str, ...],
            rows: list) -> Path:
    """Write benchmarks/results-<name>.md: `intro`, then the table of `rows` under `head`; print it and where
    it went."""
    body = table_body(intro, head, rows)
    print(body)
    path = write_results(name, title, command, body)
    print(f"wrote {path}")
    return path


def publish_section(name: str, title: str, section: str, command: str, body: str) -> Path:
    """Write `## section` of benchmarks/results-<name>.md (its machine line, command and `body`), keeping the file's
    other sections: one file holds a benchmark's results on several inputs (e.g. recordings)."""
    from selforacle.fileio import atomic_write_text

    path = results_path(name)
    sections: dict[str, str] = {}
    if path.exists():
        for part in path.read_text(encoding="utf-8").split("\n## ")[1:]:
            heading, _, text = part.partition("\n")
            sections[heading.strip()] = text.strip()
    sections[section] = f"Measured on: {machine()}\n\nCommand: `{command}`\n\n{body.strip()}"
    print(body)
    atomic_write_text(path, f"# {title}\n" + "".join(f"\n## {h}\n\n{t}\n" for h, t in sections.items()))
    print(f"wrote {path}")
    return path
