"""Atomic file writes: readers see either the old file or the whole new one, never half of it."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

log = logging.getLogger(__name__)
#: Longest part of an output's name kept in its temporary name (longer names are cut and given a hash).
TEMP_NAME_PART = 64
#: What a temporary name adds to that part at most: ".", ".", pid (7 digits), "-", 6 random, ".tmp".
TEMP_OVERHEAD = 20


def temp_prefix(name: str) -> str:
    """The start of every temporary name of output `name`: short, so a legal long name stays legal."""
    if len(name) > TEMP_NAME_PART:
        name = name[:TEMP_NAME_PART - 9] + "~" + hashlib.sha1(name.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return f".{name}."


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError, ValueError):
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike, suffix: str = "") -> int:
    """Delete temporary files of `path` left by writers that were killed (their process is gone); return how many.

    A temporary of a writer that is still running is kept, so concurrent writers never break each other.
    """
    path = Path(path)
    prefix = temp_prefix(path.name)
    pattern = re.compile(re.escape(prefix) + r"(\d+)-[0-9a-f]{6}\.tmp" + re.escape(suffix) + "$")
    removed = 0
    try:
        entries = list(os.scandir(path.parent))
    except OSError:
        return 0
    for entry in entries:
        match = pattern.match(entry.name)
        if match and not _pid_alive(int(match.group(1))):
            try:
                os.unlink(entry.path)
                removed += 1
            except OSError:
                pass
    return removed


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = "", *, clean: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `path`; when the block ends without error, rename it over `path`.

    The name is unique per writer (process id and a random part), so processes writing the same file at once
    never rename each other's half-written file; on an error the temporary file is removed, and temporaries a
    killed writer left behind are removed at the next write (`clean`; it lists the folder). `suffix` keeps an extension that a writer looks at
    (e.g. ".png" for matplotlib). The temporary name stays short (see `temp_prefix`).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if clean:
        remove_stale_temporaries(path, suffix)
    tmp = path.with_name(f"{temp_prefix(path.name)}{os.getpid()}-{uuid.uuid4().hex[:6]}.tmp{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_bytes(path: str | os.PathLike, data: bytes, *, durable: bool = True) -> None:
    """Write `data` to a temporary file beside `path`, then rename it over `path`.

    `durable` also fsyncs before the rename (survives a power cut, costs a few ms) and removes stale temporaries
    of `path`; frames of a recording skip both (listing a folder of thousands of frames per frame would cost).
    """
    with replacing(path, clean=durable) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        if durable:
            fh.flush()
            os.fsync(fh.fileno())


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """UTF-8 `text` written atomically (JSON, CSV, Markdown); a debug line names the file (`selforacle -v`)."""
    atomic_write_bytes(path, text.encode("utf-8"))
    log.debug("wrote %s (%d characters)", path, len(text))


def json_text(data: Any) -> str:
    """The JSON SelfOracle writes and prints: indented, NaN refused (JSON has no NaN: use None for null)."""
    return json.dumps(data, indent=2, allow_nan=False)


def atomic_write_json(path: str | os.PathLike, data: Any) -> None:
    """`json_text(data)` written atomically."""
    atomic_write_text(path, json_text(data) + "\n")


def atomic_write_csv(path: str | os.PathLike, frame: pd.DataFrame) -> None:
    """`csv_text(frame)` written atomically."""
    atomic_write_text(path, csv_text(frame))


#: Characters that make the csv module quote a cell.
_QUOTED = re.compile(r'[,"\r\n]')


def _cells(column: pd.Series) -> list[str] | None:
    """A column's cells as `DataFrame.to_csv` writes them, where a plain conversion gives exactly that (integers,
    booleans, float64 by repr with NaN empty, text needing no quotes); None otherwise."""
    values = column.to_numpy()
    if values.dtype.kind in "iub":
        return [str(v) for v in values.tolist()]
    if values.dtype == np.float64:
        return ["" if v != v else repr(v) for v in values.tolist()]
    if values.dtype == object and all(type(v) is str and v and not _QUOTED.search(v) for v in values.tolist()):
        return values.tolist()
    return None


def csv_text(frame: pd.DataFrame) -> str:
    """`frame.to_csv(index=False)`: the same text, formatted by plain string conversion when every column allows it
    (a study writes tables of millions of cells, where pandas' writer is the slower by about half)."""
    header = [str(c) for c in frame.columns]
    columns = [_cells(frame.iloc[:, i]) for i in range(frame.shape[1])] if frame.shape[1] >= 2 else [None]
    if any(c is None for c in columns) or any(not h or _QUOTED.search(h) for h in header):
        return frame.to_csv(index=False)
    lines = [",".join(header), *(",".join(row) for row in zip(*columns, strict=True))]
    return os.linesep.join(lines) + os.linesep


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


def read_csv_table(path: str | os.PathLike, header_hint: str = "a header line") -> tuple[list[str], list[list[str]], list[int]]:
    """(header, rows, line numbers) of a CSV file with a header; blank lines skipped, a UTF-8 BOM accepted.

    DataError (naming the file and line) for a missing, unreadable or non-UTF-8 file, an empty one, or a row
    whose number of fields differs from the header's.
    """
    import csv

    from selforacle.errors import DataError

    path = Path(path)
    rows: list[list[str]] = []
    lines: list[int] = []
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            header = next(reader, None)
            for row in reader:
                if not row or (len(row) == 1 and not row[0].strip()):
                    continue  # blank line
                if header is not None and len(row) != len(header):
                    raise DataError(f"{path}: line {reader.line_num}: {len(row)} fields, the header has {len(header)}")
                rows.append(row)
                lines.append(reader.line_num)
    except FileNotFoundError as exc:
        raise DataError(f"{path}: no such file") from exc
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a UTF-8 text file (byte {exc.start}: {exc.reason})") from exc
    except (csv.Error, OSError) as exc:
        raise DataError(f"{path}: cannot read CSV: {exc}") from exc
    if header is None:
        raise DataError(f"{path}: empty file (expected {header_hint})")
    return [c.strip() for c in header], rows, lines
