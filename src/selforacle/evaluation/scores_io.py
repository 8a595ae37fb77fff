"""Read and validate per-frame scores (SCORES.csv: run, frame, misbehaviour, loss) for the offline evaluation.

Strict on purpose: a silently mis-parsed cell would change the labels. Every problem raises `DataError` naming the
line (CSV) or row (DataFrame), the column and the value. An empty loss cell means "not scored"; the text 'NaN'
or an infinite value is an error, so that a broken scorer cannot pass for an unscored frame.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from selforacle.errors import DataError
from selforacle.fileio import read_csv_table

#: Columns SCORES.csv must have (`run` is optional: without it all rows are one run).
REQUIRED_COLUMNS: tuple[str, ...] = ("frame", "misbehaviour", "loss")
#: Run name given to all rows of a table without a `run` column.
SINGLE_RUN = "0"
_NAN_WORDS = {"nan", "+nan", "-nan"}


def _where(i: int, lines: np.ndarray | None) -> str:
    return f"line {int(lines[i])}" if lines is not None else f"row {i}"


def _text(col: pd.Series) -> pd.Series:
    """Cells as stripped strings ('' for missing), converting each distinct value once."""
    codes, uniques = pd.factorize(col.to_numpy(dtype=object), use_na_sentinel=True)
    cleaned = np.array([str(v).strip() for v in uniques] + [""], dtype=object)  # code -1 (missing) -> ""
    return pd.Series(cleaned[codes], index=col.index, dtype=object)


def _numbers(col: pd.Series, name: str, lines: np.ndarray | None, *, allow_empty: bool) -> np.ndarray:
    """Parse one column to float64 (NaN for allowed empty cells); raise on text, NaN words and infinities."""
    if pd.api.types.is_bool_dtype(col.dtype):
        return col.to_numpy(dtype=np.float64)
    if pd.api.types.is_numeric_dtype(col.dtype):
        values = col.to_numpy(dtype=np.float64)
        bad = np.isinf(values) | (np.isnan(values) & (not allow_empty))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = "an empty cell" if np.isnan(values[i]) else f"an infinite value ({values[i]})"
            raise DataError(f"{_where(i, lines)}: column {name!r}: {what} is not allowed")
        return values
    text = _text(col)
    values = pd.to_numeric(text.where(text != "", "nan"), errors="coerce").to_numpy(dtype=np.float64)
    empty = (text == "").to_numpy()
    bad = (np.isnan(values) & ~empty) | np.isinf(values) | (empty & (not allow_empty))
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raw = text.iloc[i]
        if empty[i]:
            why = "empty cell is not allowed"
        elif raw.lower() in _NAN_WORDS:
            why = f"{raw!r} is not allowed" + (" (leave the cell empty for an unscored frame)" if allow_empty else "")
        elif np.isinf(values[i]):
            why = f"infinite value {raw!r} is not allowed"
        else:
            why = f"{raw!r} is not a number"
        raise DataError(f"{_where(i, lines)}: column {name!r}: {why}")
    return values


def _misbehaviour(col: pd.Series, lines: np.ndarray | None) -> np.ndarray:
    if not (pd.api.types.is_numeric_dtype(col.dtype) or pd.api.types.is_bool_dtype(col.dtype)):
        lowered = _text(col).str.lower()
        col = lowered.replace({"true": "1", "false": "0"})
    values = _numbers(col, "misbehaviour", lines, allow_empty=False)
    bad = (values != 0) & (values != 1)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise DataError(f"{_where(i, lines)}: column 'misbehaviour': {col.iloc[i]!r} is not 0 or 1")
    return values.astype(np.int8)


def _run_ranks(names: np.ndarray) -> np.ndarray:
    """Each distinct run name's place in the sort order: numeric when every name is an integer (ties, such as
    '1' and '01', by the names), else by the names themselves."""
    as_num = pd.to_numeric(pd.Series(names, dtype=object), errors="coerce").to_numpy(dtype=np.float64)
    numeric = bool(np.isfinite(as_num).all() and (as_num == np.floor(as_num)).all())
    order = sorted(range(len(names)), key=(lambda i: (as_num[i], names[i])) if numeric else names.__getitem__)
    ranks = np.empty(len(names), dtype=np.int64)
    ranks[order] = np.arange(len(names))
    return ranks


def check_scores(df: pd.DataFrame, *, lines: np.ndarray | None = None) -> pd.DataFrame:
    """Validate a scores table and return a clean copy: run (str), frame (int64), misbehaviour (int8), loss (float64).

    Rows are sorted by run, then frame; extra columns are dropped. `lines` (the file line of each row) makes
    messages say "line N" instead of "row i".

    Raises
    ------
    DataError : missing columns, empty/non-numeric/NaN-text/infinite cells, non-integer frames, misbehaviour
        other than 0/1, or a frame number repeated within a run.
    """
    df = df.reset_index(drop=True)
    missing = [c for c in REQUIRED_COLUMNS if c not in df.columns]
    if missing:
        raise DataError(
            f"missing column(s) {', '.join(missing)}; found: {', '.join(map(str, df.columns)) or 'none'} "
            f"(need run (optional), frame, misbehaviour, loss)"
        )
    if "run" in df.columns:
        runs = _text(df["run"])
        empty = (runs == "").to_numpy()
        if empty.any():
            raise DataError(f"{_where(int(np.flatnonzero(empty)[0]), lines)}: column 'run': empty cell")
    else:
        runs = pd.Series([SINGLE_RUN] * len(df), dtype=object)
    frame = _numbers(df["frame"], "frame", lines, allow_empty=False)
    fractional = frame != np.floor(frame)
    if fractional.any():
        i = int(np.flatnonzero(fractional)[0])
        raise DataError(f"{_where(i, lines)}: column 'frame': {df['frame'].iloc[i]!r} is not an integer")
    out = pd.DataFrame(
        {
            "run": runs.astype(object),
            "frame": frame.astype(np.int64),
            "misbehaviour": _misbehaviour(df["misbehaviour"], lines),
            "loss": _numbers(df["loss"], "loss", lines, allow_empty=True),
            "_row": np.arange(len(df)),
        }
    )
    codes, names = pd.factorize(out["run"].to_numpy(dtype=object))
    rank = _run_ranks(np.asarray(names, dtype=object))[codes]
    frames = out["frame"].to_numpy()
    order = np.lexsort((frames, rank))  # by run, then frame
    out = out.iloc[order]
    rank, frames = rank[order], frames[order]
    dup = np.flatnonzero((rank[1:] == rank[:-1]) & (frames[1:] == frames[:-1]))
    if len(dup):
        first = out.iloc[int(dup[0])]
        same = (out["run"] == first["run"]) & (out["frame"] == first["frame"])
        where = " and ".join(_where(int(i), lines) for i in sorted(out.loc[same, "_row"])[:2])
        raise DataError(f"{where}: duplicate frame {first['frame']} in run {first['run']!r}")
    return out.drop(columns=["_row"]).reset_index(drop=True)


def read_scores(path: str | os.PathLike) -> pd.DataFrame:
    """Read SCORES.csv (header, columns run (optional), frame, misbehaviour, loss, any others ignored) and validate."""
    path = Path(path)
    names, rows, lines = read_csv_table(path, "a header with run,frame,misbehaviour,loss")
    if not rows:
        raise DataError(f"{path}: no data rows after the header")
    repeated = sorted({c for c in names if names.count(c) > 1})
    if repeated:
        raise DataError(f"{path}: line 1: repeated column name(s) {', '.join(repeated)}")
    raw = pd.DataFrame(rows, columns=names, dtype=object)
    try:
        return check_scores(raw, lines=np.asarray(lines))
    except DataError as exc:
        raise DataError(f"{path}: {exc}") from exc


def split_runs(df: pd.DataFrame) -> list[tuple[str, pd.DataFrame]]:
    """(run, rows) per run of a checked table, in its (already sorted) order."""
    if len(df) == 0:
        return []
    runs = df["run"].to_numpy()
    cuts = np.flatnonzero(runs[1:] != runs[:-1]) + 1
    bounds = np.concatenate([[0], cuts, [len(df)]])
    return [(str(runs[lo]), df.iloc[lo:hi]) for lo, hi in zip(bounds[:-1], bounds[1:], strict=True)]
