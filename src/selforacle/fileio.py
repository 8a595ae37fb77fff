"""Atomic file writes: readers see either the old file or the whole new one, never half of it."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path beside `path`; when the block ends without error, rename it over `path`.

    The name is unique per writer (process id and a random part), so processes writing the same file at once
    never rename each other's half-written file; on an error the temporary file is removed. `suffix` keeps an
    extension that a writer looks at (e.g. ".png" for matplotlib).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = True) -> None:
    """Write `data` to a temporary file beside `path`, then rename it over `path`.

    `durable` also fsyncs before the rename (survives a power cut, costs a few ms); frames of a recording skip it.
    """
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, data: Any) -> None:
    """JSON with NaN refused (JSON has no NaN: use None for null)."""
    atomic_write_text(path, json.dumps(data, indent=2, allow_nan=False) + "\n")


def atomic_write_csv(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    atomic_write_text(path, frame.to_csv(index=False))


def load_tagged(path: str | os.PathLike, fmt: str, what: str) -> dict[str, Any]:
    """Load a `torch.save`d dict whose "format" is `fmt`, safely: weights_only=True, so the file cannot run code.

    DataError (naming `what`, e.g. "monitor") for a missing, unreadable, unsafe or foreign file.
    """
    import torch

    from selforacle.errors import DataError

    path = Path(path)
    if not path.is_file():
        raise DataError(f"{what} file not found: {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises several types for a corrupt or unsafe file
        raise DataError(f"{path} is not a loadable {what} file: {exc}".splitlines()[0]) from exc
    if not isinstance(payload, dict) or payload.get("format") != fmt:
        raise DataError(f"{path} is not a SelfOracle {what} file (expected format {fmt!r})")
    return payload
