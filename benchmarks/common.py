"""Helpers shared by the benchmark scripts: machine description and writing a results section."""

from __future__ import annotations

import datetime as _dt
import os
import platform
from pathlib import Path

import torch

HERE = Path(__file__).resolve().parent


def machine() -> str:
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores visible, torch {torch.__version__}, "
            f"{_dt.date.today().isoformat()}")


def write_results(name: str, title: str, command: str, body: str) -> Path:
    """Write benchmarks/results-<name>.md (atomically) with the command that produced it."""
    from selforacle.fileio import atomic_write_text

    path = HERE / f"results-{name}.md"
    text = f"# {title}\n\nMeasured on: {machine()}\n\nCommand: `{command}`\n\n{body.strip()}\n"
    atomic_write_text(path, text)
    return path
