"""Helpers shared by the benchmark scripts: machine description and writing a results section."""

from __future__ import annotations

import datetime as _dt
import os
import platform
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent
#: Where results-*.md go; `run_all --quick` points it at a scratch folder so recorded figures stay as they are.
RESULTS_ENV = "SELFORACLE_BENCH_RESULTS"


def results_path(name: str) -> Path:
    """benchmarks/results-<name>.md, or the same name under $SELFORACLE_BENCH_RESULTS when that is set."""
    return Path(os.environ.get(RESULTS_ENV) or HERE) / f"results-{name}.md"


def machine() -> str:
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, torch {torch.__version__}, "
            f"{_dt.date.today().isoformat()}")


def write_results(name: str, title: str, command: str, body: str) -> Path:
    """Write benchmarks/results-<name>.md (atomically) with the command that produced it."""
    from selforacle.fileio import atomic_write_text

    path = results_path(name)
    text = f"# {title}\n\nMeasured on: {machine()}\n\nCommand: `{command}`\n\n{body.strip()}\n"
    atomic_write_text(path, text)
    return path


def publish(name: str, title: str, command: str, intro: str, head: list[str] | tuple[str, ...],
            rows: list) -> Path:
    """Write benchmarks/results-<name>.md: `intro`, then the table of `rows` under `head`; print it and where
    it went."""
    from selforacle.report.tables import markdown_rows

    body = intro.strip() + "\n\n" + "\n".join(markdown_rows(list(head), [[str(v) for v in row] for row in rows]))
    print(body)
    path = write_results(name, title, command, body)
    print(f"wrote {path}")
    return path
