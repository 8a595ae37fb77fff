"""The forecaster benchmark scores its windows with the study's evaluation, so the two quote one figure."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.forecaster_study import LABELLING, aucs, windows_of  # noqa: E402

from selforacle.evaluation.labelling import label_scores  # noqa: E402
from selforacle.evaluation.metrics import auc_arrays  # noqa: E402
from selforacle.labels import ANOMALOUS  # noqa: E402


def _study(seed: int = 3):
    """Four runs on two tracks, each with two misbehaviours (so a restart), and values that rise before them."""
    rng = np.random.default_rng(seed)
    runs, data, scores = {}, {}, {}
    for i in range(4):
        name = f"dave2-{'ab'[i % 2]}-fog-{i}"
        m = np.zeros(400, dtype=np.int8)
        m[[150 + 10 * i, 320]] = 1
        values = rng.random(400) + np.convolve(m, np.ones(60), "full")[59:459][:400]
        runs[name] = SimpleNamespace(model="dave2", condition="fog", track="ab"[i % 2])
        data[name] = SimpleNamespace(misbehaviour=m)
        scores[name] = values
    return _Data(runs, data), data, scores


class _Data:
    """What `windows_of` reads of the benchmark's `StudyData`: each run's metadata and misbehaviour flags."""

    def __init__(self, runs, data):
        self.runs, self._data = runs, data

    def __getitem__(self, name):
        return self._data[name]


def test_the_benchmark_windows_are_the_study_s_windows_restarts_included():
    study_data, data, scores = _study()
    k = 4
    ours = windows_of(scores, study_data, dict.fromkeys(scores, k))
    table = pd.concat([pd.DataFrame({"run": n, "frame": np.arange(len(s)), "misbehaviour": data[n].misbehaviour,
                                     "loss": s}) for n, s in scores.items()], ignore_index=True)
    study = label_scores(table, filter_k=k, **LABELLING)
    cols = ["run", "kind", "first_frame", "last_frame", "score"]
    pd.testing.assert_frame_equal(ours[cols].reset_index(drop=True), study[cols].reset_index(drop=True))
    assert set(ours["track"]) == {"a", "b"} and set(ours["model"]) == {"dave2"}


def test_the_benchmark_auc_is_the_study_s_with_run_and_road_intervals():
    study_data, _, scores = _study()
    w = windows_of(scores, study_data, dict.fromkeys(scores, 1))
    res = aucs(w)
    roc, prc = auc_arrays((w["kind"] == ANOMALOUS).to_numpy(), w["score"].to_numpy())
    assert (res["prc"], res["roc"]) == (prc, roc)
    assert res["anomalous"] == int((w["kind"] == ANOMALOUS).sum()) > 0
    lo, hi = res["prc_ci"]
    assert 0 <= lo <= hi <= 1 and res["prc_road_ci"] is not None
