"""White-box kinds and trend variants in the study: per-driving-model monitors, derived trends, report rows."""

import numpy as np
import pytest

import selforacle.sdc.grid as grid
from selforacle.data.synthetic import road_frames, write_recording
from selforacle.errors import DataError
from selforacle.evaluation.study import StudyConfig, run_study
from selforacle.evaluation.whitebox_study import ByDrivingModel, check_study_monitors


def test_study_with_whitebox_and_trend_kinds(tmp_path, monkeypatch):
    write_recording(tmp_path / "data" / "collect-lake", road_frames(200, seed=3))
    monkeypatch.setattr(grid, "load_agent", lambda spec, **kw: "expert")  # drives; dave2's monitor watches
    cfg = StudyConfig(out=tmp_path, models=("dave2",), tracks=("lake",), conditions=("nominal", "fog"),
                      monitors=("sae", "sae-trend", "mcdropout", "mcdropout-trend"), laps=1, max_seconds=8.0,
                      workers=1, monitor_epochs={"sae": 1}, trend_horizon=6, quick=True, samples_per_epoch=None,
                      side_cameras=False)
    report = run_study(cfg, log=lambda *_: None).read_text()
    for name in ("MCDROPOUT", "MCDROPOUT-TREND", "SAE-TREND"):
        assert f"| {name} |" in report
    assert (tmp_path / "monitors" / "mcdropout-dave2.pt").is_file()
    from selforacle.evaluation.store import ResultsStore

    store = ResultsStore(tmp_path / "results.sqlite")
    mc = store.scores("MCDROPOUT")
    trend = store.scores("MCDROPOUT-TREND")
    assert len(mc) == len(trend) > 0
    assert np.isfinite(mc["loss"]).any() and np.isfinite(trend["loss"]).any()
    assert np.isnan(trend["loss"].to_numpy()[:6]).all()  # no trend before the horizon


def test_trend_needs_its_base_and_members_share_a_scale():
    with pytest.raises(DataError, match="needs lstm"):
        check_study_monitors(("sae", "lstm-trend"))
    with pytest.raises(DataError):
        ByDrivingModel("mcdropout", {})
