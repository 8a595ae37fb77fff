"""The stressor runs in the study's results: their own Table 1 scope and per-condition group, kept out of the
weather totals, and a report sentence on how far the monitors are above chance there."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from selforacle.evaluation.store import ResultsStore
from selforacle.evaluation.study_results import (
    STRESSOR_SCOPE,
    WEATHER_GROUP,
    Labelling,
    MonitorInfo,
    compute_results,
)
from selforacle.report.tables import per_condition_lines

N = 900
#: condition -> first frames of its misbehaviour episodes (each 12 frames long)
RUNS = {"nominal": [], "fog": [200, 600], "delay": [300, 700]}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("stressors")
    rng = np.random.default_rng(1)
    info = {"sae": MonitorInfo("sae", "SAE", 4, {0.05: 1.3, 0.01: 1.5}, "gamma", {})}
    grid = []
    with ResultsStore(out / "results.sqlite") as store:
        for condition, starts in RUNS.items():
            m = np.zeros(N, dtype=int)
            loss = rng.gamma(20.0, 0.05, N)
            for s in starts:
                m[s:s + 12] = 1
                if condition == "fog":  # the image monitor sees the weather before its failures, not the delay
                    loss[s - 100:s] += 1.0
            sid = store.put_setting("dave2", "lake", condition, "normal", fps=12.0, frames=N)
            store.put_frames(sid, np.arange(N), m, crashed=np.zeros(N, dtype=int), obe=m,
                             intensity=np.linspace(0, 1, N))
            store.put_distances(sid, "SAE", np.arange(N), loss)
            grid.append({"model": "dave2", "track": "lake", "condition": condition, "direction": "normal",
                         "laps": 1, "frames": N, "seconds": N / 12, "obes": len(starts), "crashes": 0,
                         "misbehaviours": len(starts), "recording": f"recordings/dave2-lake-{condition}"})
        return compute_results(store, out, info, Labelling(), models=["dave2"], seed=0, grid=pd.DataFrame(grid))


def test_stressor_runs_have_their_own_scope_and_stay_out_of_the_weather_totals(results):
    rows = {r["scope"]: r for r in results["rows"]}
    assert set(rows) == {"dave2", "total", STRESSOR_SCOPE}
    # the weather total sees only fog's windows: its failures were announced by the loss, so it ranks them high
    assert rows["total"]["auc_roc"] > 0.9
    assert rows[STRESSOR_SCOPE]["auc_roc"] < 0.75
    anomalous = pd.DataFrame(results["per_condition"]).set_index("condition")["anomalous_windows"]
    assert rows["total"]["tp@0.05"] + rows["total"]["fn@0.05"] == anomalous["fog"]
    assert rows[STRESSOR_SCOPE]["tp@0.05"] + rows[STRESSOR_SCOPE]["fn@0.05"] == anomalous["delay"]


def test_per_condition_rows_name_their_group_and_the_report_labels_and_judges_them(results):
    table = pd.DataFrame(results["per_condition"])
    assert dict(zip(table["condition"], table["group"], strict=True)) == {"fog": WEATHER_GROUP,
                                                                          "delay": STRESSOR_SCOPE}
    text = "\n".join(per_condition_lines(results["per_condition"], None))
    assert f"| monitor | fog | delay ({STRESSOR_SCOPE}) |" in text
    assert "Under the stressors, whose images stay nominal, the best strict AUC-PRC is" in text
