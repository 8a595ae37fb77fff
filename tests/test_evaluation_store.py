"""SQLite results store: transactions, crash safety, reopening, idempotent writes and round trips."""

from __future__ import annotations

import sqlite3
import subprocess
import sys
import textwrap

import numpy as np
import pandas as pd
import pytest

from selforacle.errors import DataError
from selforacle.evaluation.metrics import METRIC_KEYS, evaluate_scores, metrics_at
from selforacle.evaluation.store import ResultsStore


def count(path, table):
    with sqlite3.connect(path) as db:
        return db.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]


def fill(store, n=400, seed=0):
    rng = np.random.default_rng(seed)
    sid = store.put_setting("dave2", "lake", "rain", 1, intensity=0.5)
    m = np.zeros(n, int)
    m[200:205] = 1
    store.put_frames(sid, np.arange(n), m, crashed=m, obe=np.zeros(n, int), intensity=np.linspace(0, 1, n))
    loss = rng.random(n)
    loss[:2] = np.nan
    store.put_distances(sid, "sae", np.arange(n), loss)
    return sid, m, loss


def test_wal_schema_and_reopen_sees_committed_rows(tmp_path):
    path = tmp_path / "results.db"
    with ResultsStore(path) as store:
        sid, m, loss = fill(store)
        store.mark_done("score/sae/1", frames=400)
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"settings", "frames", "distances", "windows", "prec_recall", "steps", "monitors", "meta"} <= tables
    with ResultsStore(path) as store:
        assert store.setting_id("dave2", "lake", "rain", "1") == sid
        assert store.settings()["info"].iloc[0] == {"intensity": 0.5}
        assert store.is_done("score/sae/1") and not store.is_done("score/sae/2")
        assert store.step_info("score/sae/1") == {"frames": 400}
        scores = store.scores("sae")
        assert len(scores) == 400 and np.isnan(scores["loss"].iloc[0])  # NULL comes back as NaN
        np.testing.assert_array_equal(scores["misbehaviour"], m)
        assert store.frames(sid)["crashed"].sum() == 5
        assert store.has_distances(sid, "sae") and not store.has_distances(sid, "vae")


def test_rerun_writes_no_duplicates(tmp_path):
    path = tmp_path / "r.db"
    with ResultsStore(path) as store:
        for _ in range(2):
            sid, _, _ = fill(store)
            metrics, windows = evaluate_scores(store.scores("sae"), 0.9)
            store.put_windows(sid, "sae", windows, window=30, reaction=50, healing=60, filter_k=1)
            store.put_metrics("sae", "total", metrics, theta=0.9, epsilon=0.05, window=30, reaction=50,
                              healing=60, filter_k=1)
            store.put_monitor("sae", "sae", params={"epochs": 1}, seed=0)
            store.mark_done("k")
    assert [count(path, t) for t in ("settings", "frames", "distances", "prec_recall", "steps", "monitors")] == [
        1, 400, 400, 1, 1, 1]
    assert count(path, "windows") == len(windows)


def test_failed_transaction_rolls_back_everything(tmp_path):
    path = tmp_path / "r.db"
    with ResultsStore(path) as store:
        sid, _, _ = fill(store)
        with pytest.raises(RuntimeError), store.transaction():
            store.put_distances(sid, "vae", np.arange(400), np.ones(400))
            store.mark_done("score/vae")
            raise RuntimeError("killed halfway")
        assert not store.has_distances(sid, "vae") and not store.is_done("score/vae")
        # a constraint violation inside a write method rolls back that write only
        with pytest.raises(sqlite3.IntegrityError):
            store.put_frames(sid, [0, 0], [0, 1])  # duplicate frame
        assert len(store.frames(sid)) == 400
        # nested: the inner failure is caught, the outer work commits
        with store.transaction():
            store.mark_done("outer")
            try:
                with store.transaction():
                    store.mark_done("inner")
                    raise ValueError
            except ValueError:
                pass
        assert store.is_done("outer") and not store.is_done("inner")
    assert count(path, "distances") == 400


def test_killed_process_leaves_no_half_result(tmp_path):
    path = tmp_path / "r.db"
    with ResultsStore(path) as store:
        fill(store)
    script = textwrap.dedent(f"""
        import os, signal
        import numpy as np
        from selforacle.evaluation.store import ResultsStore
        store = ResultsStore({str(path)!r})
        sid = store.setting_id("dave2", "lake", "rain", 1)
        with store.transaction():
            store.put_distances(sid, "cae", np.arange(400), np.ones(400))
            store.put_distances(sid, "sae", np.arange(10), np.zeros(10))  # replaces the committed rows
            os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=60)
    assert proc.returncode != 0
    with ResultsStore(path) as store:
        sid = store.setting_id("dave2", "lake", "rain", 1)
        assert not store.has_distances(sid, "cae")
        assert len(store.scores("sae")) == 400
    with sqlite3.connect(path) as db:
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"


def test_windows_and_metrics_round_trip(tmp_path):
    with ResultsStore(tmp_path / "r.db") as store:
        sid, _, _ = fill(store)
        sid2 = store.put_setting("epoch", "lake", "nominal", 1)
        store.put_frames(sid2, np.arange(300), np.zeros(300, int))
        store.put_distances(sid2, "sae", np.arange(300), np.linspace(0, 1, 300))
        scores = store.scores("sae")
        assert scores["run"].unique().tolist() == ["dave2/lake/rain/1", "epoch/lake/nominal/1"]
        metrics, windows = evaluate_scores(scores, 0.8, filter_k=3)
        settings = store.settings()
        ids = dict(zip(settings["label"], settings["id"], strict=True))
        for label, rows in windows.groupby("run"):
            store.put_windows(ids[label], "sae", rows, window=30, reaction=50, healing=60, filter_k=3)
        back = store.windows("sae", window=30, reaction=50, healing=60, filter_k=3)
        assert len(back) == len(windows)
        assert metrics_at(back, 0.8) == metrics
        assert len(store.windows("sae", window=30, reaction=10, healing=60, filter_k=3)) == 0
        assert len(store.windows("sae", window=30, reaction=50, healing=60, filter_k=3, setting_ids=[sid2])) > 0
        store.put_metrics("sae", "total", metrics, theta=0.8, window=30, reaction=50, healing=60, filter_k=3)
        row = store.metrics("sae", "total").iloc[0]
        for key in METRIC_KEYS:
            want = metrics[key]
            assert (row[key] is None or pd.isna(row[key])) if want is None else row[key] == pytest.approx(want)
        assert row["epsilon"] is None or pd.isna(row["epsilon"])


def test_not_a_store_and_newer_schema_are_data_errors(tmp_path):
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(DataError, match="not a SelfOracle results store"):
        ResultsStore(junk)
    path = tmp_path / "r.db"
    ResultsStore(path).close()
    with sqlite3.connect(path) as db:
        db.execute("UPDATE meta SET value='99' WHERE key='schema_version'")
    with pytest.raises(DataError, match="schema version 99"):
        ResultsStore(path)


def test_bad_arguments_raise_before_writing(tmp_path):
    with ResultsStore(tmp_path / "r.db") as store:
        sid = store.put_setting("m", "t", "c", "r")
        with pytest.raises(ValueError):
            store.put_distances(sid, "sae", [0, 1], [1.0])
        with pytest.raises(ValueError, match="metrics lack"):
            store.put_metrics("sae", "x", {"tp": 1}, theta=1, window=30, reaction=50, healing=60, filter_k=1)
        with pytest.raises(sqlite3.IntegrityError):
            store.put_frames(sid, [0], [2])  # misbehaviour must be 0/1


def test_two_processes_write_the_same_file(tmp_path):
    path = tmp_path / "r.db"
    ResultsStore(path).close()
    script = textwrap.dedent("""
        import sys
        import numpy as np
        from selforacle.evaluation.store import ResultsStore
        name = sys.argv[2]
        with ResultsStore(sys.argv[1]) as store:
            for i in range(25):
                sid = store.put_setting("m", "t", name, i)
                with store.transaction():
                    store.put_frames(sid, np.arange(50), np.zeros(50, int))
                    store.put_distances(sid, "sae", np.arange(50), np.ones(50))
                    store.mark_done(f"{name}/{i}")
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script, str(path), name], stderr=subprocess.PIPE)
             for name in ("a", "b")]
    errors = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    assert count(path, "steps") == 50 and count(path, "distances") == 50 * 50 and count(path, "settings") == 50


def test_a_read_only_store_reads_what_was_written_and_refuses_every_write(tmp_path):
    """What an analysis of a study folder opens: the same API, no file created, sqlite refuses writes."""
    path = tmp_path / "results.db"
    with ResultsStore(path) as store:
        sid, _, loss = fill(store)
    before = path.read_bytes() if not (tmp_path / "results.db-wal").exists() else None
    with ResultsStore(path, read_only=True) as ro:
        assert ro.scored_monitors() == {"sae"}
        assert ro.settings()["id"].tolist() == [sid]
        np.testing.assert_allclose(ro.scores("sae", [sid])["loss"].to_numpy(), loss)
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            ro.mark_done("score/sae/2")
    if before is not None:
        assert path.read_bytes() == before
    with pytest.raises(DataError, match="no results store"):
        ResultsStore(tmp_path / "missing.db", read_only=True)
    assert not (tmp_path / "missing.db").exists()
    (tmp_path / "junk.db").write_bytes(b"not a database" * 100)
    with pytest.raises(DataError, match="not a SelfOracle results store"):
        ResultsStore(tmp_path / "junk.db", read_only=True)
