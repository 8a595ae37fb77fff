"""A learned combination of a finished study's window scores, picked on two tracks and reported on the third.

    .venv/bin/python -m benchmarks.learned_combination --study DIR [--kinds NAME,NAME,...]

A combination is measured honestly when chosen on a subset and reported on the rest. This reads the
strict-protocol windows each monitor stored (unexpected-condition runs, window 30, reaction 50, healing 60
frames), joins the monitors' window scores by window, and fits a logistic regression (scikit-learn, features
standardised on the training tracks) on two tracks. It then scores the held-out track's windows; the AUCs are
over the pooled held-out predictions of the three folds, beside COMBO and the best single monitor on the same
windows. Writes benchmarks/results-learned-combination.md.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.linear_model import LogisticRegression
from sklearn.metrics import average_precision_score, roc_auc_score
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks.common import publish  # noqa: E402

DEFAULT_KINDS = "MCDROPOUT-TREND,LSTM-TREND,ATTENTION-TREND,MCDROPOUT,ATTENTION,SAE-hgradient+anisotropy-2tailed,LSTM"


def window_table(study: Path, kinds: list[str]) -> pd.DataFrame:
    """One row per strict window: its track, label and every kind's score (windows some kind lacks dropped)."""
    sql = ("SELECT w.setting_id, s.track, w.first_frame, w.last_frame, w.kind, w.score FROM windows w "
           "JOIN settings s ON s.id = w.setting_id WHERE w.monitor = ? AND w.window = 30 AND w.reaction = 50 "
           "AND w.healing = 60")
    with sqlite3.connect(f"file:{study / 'results.sqlite'}?mode=ro", uri=True) as db:
        tables = []
        for kind in [*kinds, "COMBO"]:
            part = pd.read_sql_query(sql, db, params=[kind]).rename(columns={"score": kind})
            tables.append(part.set_index(["setting_id", "track", "first_frame", "last_frame", "kind"]))
    joined = pd.concat(tables, axis=1, join="inner").dropna().reset_index()
    joined["y"] = (joined["kind"] == "anomalous").astype(int)
    return joined


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, required=True)
    parser.add_argument("--kinds", default=DEFAULT_KINDS, help="Stored monitor names used as features.")
    args = parser.parse_args()
    kinds = args.kinds.split(",")
    table = window_table(args.study, kinds)
    held_out = np.full(len(table), np.nan)
    for track in sorted(table["track"].unique()):
        train, test = table["track"] != track, table["track"] == track
        model = make_pipeline(StandardScaler(), LogisticRegression(max_iter=1000, class_weight="balanced"))
        model.fit(table.loc[train, kinds], table.loc[train, "y"])
        held_out[test.to_numpy()] = model.predict_proba(table.loc[test, kinds])[:, 1]
    y = table["y"].to_numpy()
    rows = [("learned (logistic regression, leave one track out)", held_out)]
    rows += [(name, table[name].to_numpy()) for name in ["COMBO", *kinds]]
    cells = [(name, f"{roc_auc_score(y, s):.3f}", f"{average_precision_score(y, s):.3f}") for name, s in rows]
    publish("learned-combination", "A learned combination, picked on two tracks, reported on the third",
            "python -m benchmarks.learned_combination " + " ".join(sys.argv[1:]),
            f"{len(table)} strict windows ({int(y.sum())} anomalous) that every listed monitor scored, of the "
            f"unexpected-condition runs of `{args.study}`; AUCs over the held-out tracks' windows (scikit-learn; "
            "AUC-PRC as average precision, so it differs slightly from the report's trapezoid).",
            ("score", "AUC-ROC", "AUC-PRC"), cells)

if __name__ == "__main__":
    main()
