"""White-box kinds and trend variants in the study: per-driving-model monitors, derived trends, report rows."""

import numpy as np
import pytest

import selforacle.study.grid as grid
from selforacle.errors import DataError
from selforacle.sim.synthetic import road_frames, write_recording
from selforacle.study import StudyConfig, run_study
from selforacle.study.kinds import COMBO_PARTS, check_study_monitors
from selforacle.study.whitebox import ByDrivingModel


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


def test_combination_sums_standardised_trends_on_paired_calibration_frames():
    from selforacle.monitors import make
    from selforacle.study.combination import Combination

    raw = road_frames(80, seed=6)
    sae = make("sae", epochs=1, calibration_split=0.5)
    sae.fit(np.stack([sae.preprocess(f) for f in raw]))
    mc = make("mcdropout", driving_model="dave2", passes=4, calibration_split=0.5)
    frames = np.stack([mc.preprocess(f) for f in raw])
    mc.fit(frames)
    wb = ByDrivingModel("mcdropout-trend", {"dave2": mc.with_filter("trend", trend_horizon=4)})
    ae = sae.with_filter("trend", trend_horizon=4)
    combo = Combination(wb, ae)
    assert combo.conformal_.n > 10 and np.isfinite(combo.threshold(0.05))
    z_wb = wb.for_model("dave2").score(frames)
    t_ae = ae.score(np.stack([sae.preprocess(f) for f in raw]))
    values = combo.losses(z_wb, t_ae)
    np.testing.assert_allclose(values, z_wb + (t_ae - combo.ae_scale_[0]) / combo.ae_scale_[1], equal_nan=True)
    with pytest.raises(DataError, match="needs mcdropout-trend and lstm-trend"):
        check_study_monitors(("mcdropout", "combo"))


@pytest.mark.parametrize("kinds", [("combo",), ("lstm-trend",), ("sae",), ("forecaster", "combo"), ("mcdropout-trend",)])
def test_kinds_for_names_every_part_before_what_is_derived_from_it(kinds):
    from selforacle.study.kinds import kinds_for

    needed = kinds_for(kinds)
    check_study_monitors(needed)  # a study naming only these loads them
    assert set(kinds) <= set(needed) and len(set(needed)) == len(needed)
    for kind in needed:  # a part comes before the kind made of it
        parts = (*(COMBO_PARTS if kind == "combo" else ()), *((kind[:-6],) if kind.endswith("-trend") else ()))
        assert all(needed.index(p) < needed.index(kind) for p in parts)
    assert kinds_for(("combo",)) == ("mcdropout", "mcdropout-trend", "lstm", "lstm-trend", "combo")
    assert kinds_for(("sae",)) == ("sae",)


def test_a_closed_loop_worker_loads_only_the_kinds_its_monitor_is_made_of(tmp_path, monkeypatch):
    from dataclasses import replace

    from selforacle.study import closed_loop

    loaded = []

    class Loaded:
        def for_run(self, model, track, direction):
            return self

    def loader(config):
        loaded.append(config.monitors)
        return {k: Loaded() for k in config.monitors}

    monkeypatch.setattr("selforacle.study.online.monitor_for_run", lambda m, *a: m)
    monkeypatch.setattr("selforacle.study.online.on_scoring_runtime", lambda m, runtime: m)
    monkeypatch.setattr("selforacle.oracle.OnlineOracle", lambda m, **kw: ("oracle", m))
    monkeypatch.setattr(closed_loop, "_STUDY_MONITORS", {})
    config = replace(StudyConfig(out=tmp_path), monitors=("sae", "lstm", "mcdropout", "lstm-trend",
                                                          "mcdropout-trend", "combo", "forecaster"))
    job = {"kind": "lstm-trend", "config": config, "loader": loader, "model": "dave2", "track": "lake",
           "runtime": "torch", "epsilon": 0.05, "healing_frames": 60}
    closed_loop._oracle(job)
    closed_loop._oracle(job)  # the same kind again: loaded once
    closed_loop._oracle({**job, "kind": "combo"})
    assert loaded == [("lstm", "lstm-trend"), ("mcdropout", "mcdropout-trend", "lstm", "lstm-trend", "combo")]
