"""SQLite results store of the study: settings, per-frame ground truth and errors, windows, metric rows, steps.

The only code that knows the schema (documented in docs/evaluation.md). One file, WAL journal, foreign keys on.
Every write runs in a transaction (`transaction()`, nestable via savepoints), so a killed process leaves either
the whole result or none of it; group a result with its `mark_done` step in one `with store.transaction():` and
a resumed study sees both or neither. Writes are idempotent: a rerun replaces rows by their key, never adds
duplicates. One `ResultsStore` per process (and thread); several processes may share the file.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from selforacle.errors import DataError
from selforacle.fileio import replacing
from selforacle.provenance import UNKNOWN, stamp

SCHEMA_VERSION = 1
#: Metric columns of `prec_recall`, in the order of `selforacle.evaluation.metrics.METRIC_KEYS`.
METRIC_COLUMNS: tuple[str, ...] = (
    "tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "auc_roc", "auc_prc",
    "anomalous_windows", "normal_windows",
)
LABEL_PARAMS: tuple[str, ...] = ("window", "reaction", "healing", "filter_k")
#: Step holding the report's results (`selforacle.evaluation.study_results`), and the version of their JSON.
RESULTS_STEP, RESULTS_VERSION = "report/results", 1

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS settings (
    id INTEGER PRIMARY KEY,
    model TEXT NOT NULL,
    track TEXT NOT NULL,
    condition TEXT NOT NULL,
    run TEXT NOT NULL,
    info TEXT NOT NULL DEFAULT '{}',
    UNIQUE (model, track, condition, run)
);
CREATE TABLE IF NOT EXISTS monitors (
    name TEXT PRIMARY KEY,
    kind TEXT NOT NULL,
    info TEXT NOT NULL DEFAULT '{}'
);
CREATE TABLE IF NOT EXISTS frames (
    setting_id INTEGER NOT NULL REFERENCES settings(id) ON DELETE CASCADE,
    frame INTEGER NOT NULL,
    misbehaviour INTEGER NOT NULL CHECK (misbehaviour IN (0, 1)),
    crashed INTEGER,
    obe INTEGER,
    intensity REAL,
    PRIMARY KEY (setting_id, frame)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS distances (
    setting_id INTEGER NOT NULL REFERENCES settings(id) ON DELETE CASCADE,
    monitor TEXT NOT NULL,
    frame INTEGER NOT NULL,
    loss REAL,
    PRIMARY KEY (setting_id, monitor, frame)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS windows (
    setting_id INTEGER NOT NULL REFERENCES settings(id) ON DELETE CASCADE,
    monitor TEXT NOT NULL,
    window INTEGER NOT NULL,
    reaction INTEGER NOT NULL,
    healing INTEGER NOT NULL,
    filter_k INTEGER NOT NULL,
    first_pos INTEGER NOT NULL,
    last_pos INTEGER NOT NULL,
    first_frame INTEGER NOT NULL,
    last_frame INTEGER NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('anomalous', 'normal')),
    score REAL NOT NULL,
    PRIMARY KEY (setting_id, monitor, window, reaction, healing, filter_k, first_pos)
) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS prec_recall (
    monitor TEXT NOT NULL,
    scope TEXT NOT NULL,
    theta REAL NOT NULL,
    epsilon REAL,
    window INTEGER NOT NULL,
    reaction INTEGER NOT NULL,
    healing INTEGER NOT NULL,
    filter_k INTEGER NOT NULL,
    tp INTEGER NOT NULL, fp INTEGER NOT NULL, tn INTEGER NOT NULL, fn INTEGER NOT NULL,
    tpr REAL, fpr REAL, precision REAL, f1 REAL, auc_roc REAL, auc_prc REAL,
    anomalous_windows INTEGER NOT NULL, normal_windows INTEGER NOT NULL,
    PRIMARY KEY (monitor, scope, theta, window, reaction, healing, filter_k)
);
CREATE TABLE IF NOT EXISTS steps (
    key TEXT PRIMARY KEY,
    finished_at REAL NOT NULL,
    info TEXT NOT NULL DEFAULT '{}'
);
"""


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return _real(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"cannot store {type(value).__name__} as JSON")


def _dumps(info: Mapping[str, Any]) -> str:
    return json.dumps(dict(info), sort_keys=True, default=_jsonable)


def _real(value: Any) -> float | None:
    """A float for SQLite, None for null/NaN (SQLite has no NaN)."""
    if value is None:
        return None
    value = float(value)
    return None if math.isnan(value) else value


def _opt_int(value: Any) -> int | None:
    return None if value is None or (isinstance(value, float) and math.isnan(value)) else int(value)


def _in_settings(column: str, setting_ids: Sequence[int] | None) -> tuple[str, list[int]]:
    """SQL condition (and its parameters) restricting `column` to some setting ids; none when None."""
    if setting_ids is None:
        return "", []
    ids = [int(i) for i in setting_ids]
    return (f" AND {column} IN ({','.join('?' * len(ids))})" if ids else " AND 0"), ids


def run_label(model: str, track: str, condition: str, run: str) -> str:
    """The `run` column of score and window tables read from the store: model/track/condition/run."""
    return f"{model}/{track}/{condition}/{run}"


class ResultsStore:
    """The study's results in one SQLite file (created with its schema on first open).

    Parameters
    ----------
    path : the database file.
    timeout : seconds to wait for another process's write lock before failing.
    """

    def __init__(self, path: str | os.PathLike, *, timeout: float = 60.0, read_only: bool = False) -> None:
        self.path = Path(path)
        self._depth = 0
        if read_only:  # an analysis of a finished (or running) study: nothing created, every write refused
            self._open_read_only(timeout)
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, timeout=timeout, isolation_level=None)
        except sqlite3.Error as exc:
            raise DataError(f"cannot open results store {self.path}: {exc}") from exc
        try:
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            with self.transaction():
                for statement in _statements():  # not executescript: that would commit on its own
                    self._db.execute(statement)
                row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
                if row is None:
                    self._db.execute("INSERT INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),))
                    self._db.execute("INSERT OR IGNORE INTO meta VALUES ('created_with', ?)",
                                     (json.dumps(stamp()),))
                elif int(row[0]) > SCHEMA_VERSION:
                    raise DataError(f"{self.path}: results store schema version {row[0]}; this SelfOracle reads "
                                    f"up to {SCHEMA_VERSION}: upgrade selforacle")
        except sqlite3.DatabaseError as exc:
            self._db.close()
            raise DataError(f"{self.path} is not a SelfOracle results store: {exc}") from exc
        except BaseException:
            self._db.close()
            raise

    def save_for_report(self, dest: str | os.PathLike, setting_ids: Sequence[int]) -> None:
        """Write a compacted copy of this store to `dest` (a new file, written atomically) that keeps every table
        but the per-frame rows (frames, distances, windows) of the settings outside `setting_ids`: what a report
        renders from (its timelines read the per-frame rows of a few runs), at a fraction of the size, in one
        file without a write-ahead log."""
        dest = Path(dest)
        if dest.exists():
            raise DataError(f"{dest} exists: give a new file")
        if dest.resolve() == self.path.resolve():
            raise DataError(f"{dest} is the store itself")
        with replacing(dest, ".sqlite") as tmp:
            copy = sqlite3.connect(tmp, isolation_level=None)
            try:
                self._db.backup(copy)
                keep, ids = _in_settings("setting_id", setting_ids)
                for table in ("windows", "distances", "frames"):
                    # `keep` is " AND setting_id IN (...)": every row outside it goes
                    copy.execute(f"DELETE FROM {table} WHERE NOT (1{keep})", ids)
                copy.execute("PRAGMA journal_mode=DELETE")
                copy.execute("VACUUM")
            finally:
                copy.close()

    def _open_read_only(self, timeout: float) -> None:
        """Open an existing store read-only (sqlite refuses writes) and check its schema version."""
        if not self.path.is_file():
            raise DataError(f"no results store at {self.path}")
        try:
            self._db = sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True, timeout=timeout,
                                       isolation_level=None)
            row = self._db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        except sqlite3.DatabaseError as exc:
            raise DataError(f"{self.path} is not a SelfOracle results store: {exc}") from exc
        if row is None or int(row[0]) > SCHEMA_VERSION:
            self._db.close()
            raise DataError(f"{self.path}: results store schema version {row[0] if row else 'missing'}; this "
                            f"SelfOracle reads up to {SCHEMA_VERSION}")

    # -- connection and transactions ------------------------------------------------------------------------
    def close(self) -> None:
        """Close the connection (committed data is on disk already)."""
        self._db.close()

    def __enter__(self) -> ResultsStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """All writes inside commit together or not at all; nested blocks are savepoints (inner failures roll
        back only themselves when caught)."""
        name = f"sp{self._depth}"
        self._db.execute("BEGIN IMMEDIATE" if self._depth == 0 else f"SAVEPOINT {name}")
        self._depth += 1
        try:
            yield self._db
        except BaseException:
            self._depth -= 1
            if self._depth == 0:
                self._db.execute("ROLLBACK")
            else:
                self._db.execute(f"ROLLBACK TO {name}")
                self._db.execute(f"RELEASE {name}")
            raise
        self._depth -= 1
        if self._depth > 0:
            self._db.execute(f"RELEASE {name}")
            return
        try:
            self._db.execute("COMMIT")
        except BaseException:
            if self._db.in_transaction:
                self._db.execute("ROLLBACK")
            raise

    def _query(self, sql: str, params: Sequence[Any] = ()) -> pd.DataFrame:
        cur = self._db.execute(sql, params)
        return pd.DataFrame(cur.fetchall(), columns=[d[0] for d in cur.description])

    # -- settings and monitors ------------------------------------------------------------------------------
    def put_setting(self, model: str, track: str, condition: str, run: str | int, **info: Any) -> int:
        """Id of the setting (model, track, condition, run), created if new; `info` is merged into its JSON."""
        key = (str(model), str(track), str(condition), str(run))
        with self.transaction():
            row = self._db.execute(
                "SELECT id, info FROM settings WHERE model=? AND track=? AND condition=? AND run=?", key
            ).fetchone()
            if row is None:
                cur = self._db.execute(
                    "INSERT INTO settings (model, track, condition, run, info) VALUES (?, ?, ?, ?, ?)",
                    (*key, _dumps(info)),
                )
                return int(cur.lastrowid)
            if info:
                merged = {**json.loads(row[1]), **json.loads(_dumps(info))}
                self._db.execute("UPDATE settings SET info=? WHERE id=?", (_dumps(merged), row[0]))
            return int(row[0])

    def setting_id(self, model: str, track: str, condition: str, run: str | int) -> int | None:
        """Id of an existing setting, None if unknown."""
        row = self._db.execute(
            "SELECT id FROM settings WHERE model=? AND track=? AND condition=? AND run=?",
            (str(model), str(track), str(condition), str(run)),
        ).fetchone()
        return None if row is None else int(row[0])

    def settings(self) -> pd.DataFrame:
        """All settings: id, model, track, condition, run, info (a dict), label (model/track/condition/run)."""
        df = self._query("SELECT id, model, track, condition, run, info FROM settings ORDER BY id")
        df["info"] = [json.loads(s) for s in df["info"]]
        df["label"] = [run_label(*r) for r in df[["model", "track", "condition", "run"]].itertuples(index=False)]
        return df

    def put_monitor(self, name: str, kind: str, **info: Any) -> None:
        """Record a monitor (e.g. kind, get_params(), version, seed, file); replaces an earlier record."""
        with self.transaction():
            self._db.execute(
                "INSERT INTO monitors (name, kind, info) VALUES (?, ?, ?) "
                "ON CONFLICT (name) DO UPDATE SET kind=excluded.kind, info=excluded.info",
                (name, kind, _dumps(info)),
            )

    def provenance(self) -> dict[str, Any]:
        """What created this store (selforacle version, time); `UNKNOWN` for a store made before it was kept."""
        row = self._db.execute("SELECT value FROM meta WHERE key = 'created_with'").fetchone()
        return json.loads(row[0]) if row else dict(UNKNOWN)

    def add_invocation(self, command: str) -> None:
        """Record that `command` starts working on this store now, with what runs it (`stamp`: version, commit,
        time): a folder made over several invocations names each one and its code."""
        with self.transaction():
            entries = self.invocations() + [{"command": command, **stamp()}]
            self._db.execute("INSERT OR REPLACE INTO meta VALUES ('invocations', ?)", (json.dumps(entries),))

    def invocations(self) -> list[dict[str, Any]]:
        """The recorded invocations, oldest first (none in a store made before they were kept)."""
        row = self._db.execute("SELECT value FROM meta WHERE key = 'invocations'").fetchone()
        return list(json.loads(row[0])) if row else []

    def monitors(self) -> pd.DataFrame:
        """All monitor records: name, kind, info (a dict)."""
        df = self._query("SELECT name, kind, info FROM monitors ORDER BY name")
        df["info"] = [json.loads(s) for s in df["info"]]
        return df

    def scored_monitors(self) -> set[str]:
        """The names of the monitors with stored per-frame values."""
        return {str(r[0]) for r in self._db.execute("SELECT DISTINCT monitor FROM distances")}

    # -- per-frame data -------------------------------------------------------------------------------------
    def put_frames(
        self,
        setting_id: int,
        frames: Sequence[int] | np.ndarray,
        misbehaviour: Sequence[int] | np.ndarray,
        *,
        crashed: Sequence[int] | np.ndarray | None = None,
        obe: Sequence[int] | np.ndarray | None = None,
        intensity: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Replace the ground truth of a setting: frame numbers and misbehaviour (0/1), optional details."""
        n = len(frames)
        cols = [np.asarray(c) if c is not None else [None] * n for c in (crashed, obe, intensity)]
        if any(len(c) != n for c in (misbehaviour, *cols)):
            raise ValueError("frames, misbehaviour and the optional columns must have equal lengths")
        rows = [
            (int(setting_id), int(f), int(m), _opt_int(c), _opt_int(o), _real(i))
            for f, m, c, o, i in zip(frames, misbehaviour, *cols, strict=True)
        ]
        with self.transaction():
            self._db.execute("DELETE FROM frames WHERE setting_id=?", (int(setting_id),))
            self._db.executemany("INSERT INTO frames VALUES (?, ?, ?, ?, ?, ?)", rows)

    def frames(self, setting_id: int) -> pd.DataFrame:
        """Ground truth of a setting: frame, misbehaviour, crashed, obe, intensity (by frame)."""
        return self._query(
            "SELECT frame, misbehaviour, crashed, obe, intensity FROM frames WHERE setting_id=? ORDER BY frame",
            (int(setting_id),),
        )

    def put_distances(
        self, setting_id: int, monitor: str, frames: Sequence[int] | np.ndarray, losses: Sequence[float] | np.ndarray
    ) -> None:
        """Replace one monitor's per-frame errors of a setting (NaN = not scored, stored as NULL)."""
        if len(frames) != len(losses):
            raise ValueError(f"{len(frames)} frames but {len(losses)} losses")
        rows = [(int(setting_id), monitor, int(f), _real(x)) for f, x in zip(frames, losses, strict=True)]
        with self.transaction():
            self._db.execute("DELETE FROM distances WHERE setting_id=? AND monitor=?", (int(setting_id), monitor))
            self._db.executemany("INSERT INTO distances VALUES (?, ?, ?, ?)", rows)

    def has_distances(self, setting_id: int, monitor: str) -> bool:
        """Whether a monitor's errors of a setting are stored."""
        row = self._db.execute(
            "SELECT 1 FROM distances WHERE setting_id=? AND monitor=? LIMIT 1", (int(setting_id), monitor)
        ).fetchone()
        return row is not None

    def scores(self, monitor: str, setting_ids: Sequence[int] | None = None) -> pd.DataFrame:
        """A scores table (run, frame, misbehaviour, loss; NaN = unscored) of one monitor, ready for
        `evaluate_scores`; run = model/track/condition/run. Frames without ground truth are left out."""
        sql = (
            "SELECT d.setting_id, d.frame, f.misbehaviour, d.loss "
            "FROM distances d JOIN frames f ON f.setting_id = d.setting_id AND f.frame = d.frame WHERE d.monitor = ?"
        )
        # a setting id condition lets SQLite read the monitor's rows by primary key instead of scanning the table
        where, params = _in_settings("d.setting_id", setting_ids) if setting_ids is not None else \
            (" AND d.setting_id IN (SELECT id FROM settings)", [])
        rows = self._db.execute(sql + where + " ORDER BY d.setting_id, d.frame", [monitor, *params]).fetchall()
        values = np.array(rows, dtype=np.float64).reshape(-1, 4)  # NULL (unscored) becomes NaN
        ids = values[:, 0].astype(np.int64)
        labels = self._labels()
        return pd.DataFrame({
            "run": pd.Series(ids).map(labels).astype(object),
            "frame": values[:, 1].astype(np.int64),
            "misbehaviour": values[:, 2].astype(np.int8),
            "loss": values[:, 3],
            "setting_id": ids,
        })

    def _labels(self) -> dict[int, str]:
        """The run label of each setting id (the `label` of `settings`)."""
        settings = self.settings()
        return dict(zip(settings["id"].astype(int), settings["label"], strict=True))

    # -- windows and metrics --------------------------------------------------------------------------------
    def put_windows(
        self, setting_id: int, monitor: str, windows: pd.DataFrame, *, window: int, reaction: int, healing: int,
        filter_k: int,
    ) -> None:
        """Replace the windows of one (setting, monitor, labelling parameters) with a window table's rows."""
        params = (int(window), int(reaction), int(healing), int(filter_k))
        rows = [
            (int(setting_id), monitor, *params, int(r.first_pos), int(r.last_pos), int(r.first_frame),
             int(r.last_frame), str(r.kind), float(r.score))
            for r in windows.itertuples(index=False)
        ]
        with self.transaction():
            self._db.execute(
                "DELETE FROM windows WHERE setting_id=? AND monitor=? AND window=? AND reaction=? AND healing=? "
                "AND filter_k=?", (int(setting_id), monitor, *params),
            )
            self._db.executemany(
                "INSERT INTO windows (setting_id, monitor, window, reaction, healing, filter_k, first_pos, "
                "last_pos, first_frame, last_frame, kind, score) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                rows,
            )

    def windows(
        self, monitor: str, *, window: int, reaction: int, healing: int, filter_k: int,
        setting_ids: Sequence[int] | None = None,
    ) -> pd.DataFrame:
        """A window table (run = model/track/condition/run, kind, positions, frames, score, setting_id) in run,
        then position order, ready for `selforacle.evaluation.metrics`."""
        sql = (
            "SELECT w.kind, w.first_pos, w.last_pos, w.first_frame, w.last_frame, w.score, w.setting_id "
            "FROM windows w JOIN settings s ON s.id = w.setting_id "
            "WHERE w.monitor=? AND w.window=? AND w.reaction=? AND w.healing=? AND w.filter_k=?"
        )
        where, params = _in_settings("w.setting_id", setting_ids)
        df = self._query(sql + where + " ORDER BY w.setting_id, w.first_pos",
                         [monitor, int(window), int(reaction), int(healing), int(filter_k), *params])
        df.insert(0, "run", df["setting_id"].map(self._labels()).astype(object))
        return df.astype({"score": np.float64})

    def put_metrics(
        self, monitor: str, scope: str, metrics: Mapping[str, Any], *, theta: float, window: int, reaction: int,
        healing: int, filter_k: int, epsilon: float | None = None,
    ) -> None:
        """Insert or replace one metric row (a metrics dict with `METRIC_COLUMNS`) under its key."""
        missing = [k for k in METRIC_COLUMNS if k not in metrics]
        if missing:
            raise ValueError(f"metrics lack {', '.join(missing)}")
        if _real(theta) is None:
            raise ValueError("theta must be a number")
        values = [_opt_int(metrics[k]) if k in ("tp", "fp", "tn", "fn", "anomalous_windows", "normal_windows")
                  else _real(metrics[k]) for k in METRIC_COLUMNS]
        cols = ("monitor", "scope", "theta", "epsilon", *LABEL_PARAMS, *METRIC_COLUMNS)
        with self.transaction():
            self._db.execute(
                f"INSERT OR REPLACE INTO prec_recall ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
                (monitor, scope, float(theta), _real(epsilon), int(window), int(reaction), int(healing),
                 int(filter_k), *values),
            )

    def metrics(self, monitor: str | None = None, scope: str | None = None) -> pd.DataFrame:
        """Metric rows (null = None), optionally of one monitor and/or scope."""
        where, params = [], []
        for col, value in (("monitor", monitor), ("scope", scope)):
            if value is not None:
                where.append(f"{col}=?")
                params.append(value)
        sql = "SELECT * FROM prec_recall" + (" WHERE " + " AND ".join(where) if where else "")
        return self._query(sql + " ORDER BY monitor, scope, filter_k, reaction, theta", params)

    # -- resumable steps ------------------------------------------------------------------------------------
    def mark_done(self, key: str, **info: Any) -> None:
        """Record a finished step (idempotent); put it in the same transaction as the step's results."""
        with self.transaction():
            self._db.execute(
                "INSERT OR REPLACE INTO steps (key, finished_at, info) VALUES (?, ?, ?)",
                (key, time.time(), _dumps(info)),
            )

    def add_seconds(self, key: str, seconds: float) -> None:
        """Accumulate `seconds` in the info of step `key` (a step's time, a monitor's training or scoring cost),
        atomically, so several worker processes can add to the same key."""
        with self.transaction():
            previous = (self.step_info(key) or {}).get("seconds", 0.0)
            self.mark_done(key, seconds=previous + seconds)

    def is_done(self, key: str) -> bool:
        """Whether a step finished (and its results were committed with it)."""
        return self._db.execute("SELECT 1 FROM steps WHERE key=?", (key,)).fetchone() is not None

    def step_info(self, key: str) -> dict[str, Any] | None:
        """The info stored with a finished step, None if it did not finish."""
        row = self._db.execute("SELECT info FROM steps WHERE key=?", (key,)).fetchone()
        return None if row is None else json.loads(row[0])

    def steps(self) -> pd.DataFrame:
        """All finished steps: key, finished_at (Unix time), info (a dict)."""
        df = self._query("SELECT key, finished_at, info FROM steps ORDER BY finished_at, key")
        df["info"] = [json.loads(s) for s in df["info"]]
        return df

    def put_results(self, results: Mapping[str, Any]) -> None:
        """Store the report's results (a JSON-able mapping) as the step `RESULTS_STEP`, replacing earlier ones."""
        self.mark_done(RESULTS_STEP, **{**results, "version": RESULTS_VERSION})

    def results(self) -> dict[str, Any] | None:
        """The report's stored results; None in a store without them (made before they were stored, or a study
        not yet evaluated)."""
        info = self.step_info(RESULTS_STEP)
        if info is not None and int(info.get("version", 0)) > RESULTS_VERSION:
            raise DataError(f"{self.path}: stored report results version {info['version']}; this SelfOracle reads "
                            f"up to {RESULTS_VERSION}: upgrade selforacle")
        return info

    def forget(self, key: str) -> None:
        """Mark a step as not finished (its results stay until rewritten)."""
        with self.transaction():
            self._db.execute("DELETE FROM steps WHERE key=?", (key,))


def _statements() -> list[str]:
    return [s.strip() for s in _SCHEMA.split(";") if s.strip()]
