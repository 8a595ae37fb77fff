"""What made a result: the package version, the seed and the time, stamped into every monitor file, driving-model
file and results store so a number can be traced back to the code that produced it."""

from __future__ import annotations

import platform
import sys
import time
from typing import Any

#: What a file written before provenance was recorded reports.
UNKNOWN: dict[str, Any] = {"selforacle_version": "unknown (written before provenance was recorded)"}


def stamp(seed: int | None = None) -> dict[str, Any]:
    """Provenance of something made now: selforacle and torch versions, Python, the seed, UTC time."""
    from selforacle.version import __version__

    out: dict[str, Any] = {"selforacle_version": __version__, "python_version": platform.python_version(),
                           "created_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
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
