"""What made a result: the package version, its git commit where it runs from a checkout, the seed and the time,
stamped into every monitor file, driving-model file and results store so a number can be traced back to the code
that produced it."""

from __future__ import annotations

import platform
import subprocess
import sys
import time
from functools import lru_cache
from pathlib import Path
from typing import Any

#: What a file written before provenance was recorded reports.
UNKNOWN: dict[str, Any] = {"selforacle_version": "unknown (written before provenance was recorded)"}


@lru_cache(maxsize=1)
def source_commit() -> str | None:
    """The short git commit of the checkout this package runs from, "+changes" appended when tracked files differ
    from it; None for an installed package (its files tracked by no git checkout, say a virtual environment inside
    one) or without git."""
    here = Path(__file__).resolve().parent

    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, timeout=10,
                              check=True).stdout.strip()

    try:
        git("ls-files", "--error-unmatch", "provenance.py")  # fails where git does not track this file
        head = git("rev-parse", "--short", "HEAD")
        return head + ("+changes" if git("status", "--porcelain", "--untracked-files=no") else "")
    except (OSError, subprocess.SubprocessError):
        return None


def stamp(seed: int | None = None) -> dict[str, Any]:
    """Provenance of something made now: selforacle version and commit (`source_commit`, where known), torch and
    Python versions, the seed, UTC time."""
    from selforacle.version import __version__

    out: dict[str, Any] = {"selforacle_version": __version__, "python_version": platform.python_version(),
                           "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    commit = source_commit()
    if commit is not None:
        out["commit"] = commit
    torch = sys.modules.get("torch")  # recorded where it is in use; never imported just for this
    if torch is not None:
        out["torch_version"] = str(torch.__version__)
    if seed is not None:
        out["seed"] = int(seed)
    return out


def of_payload(payload: dict[str, Any]) -> dict[str, Any]:
    """The provenance a loaded file carries (`UNKNOWN` for older files)."""
    value = payload.get("provenance")
    return dict(value) if isinstance(value, dict) else dict(UNKNOWN)
