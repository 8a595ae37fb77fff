"""The per-run conformal threshold: the highest of the calibration runs' own conformal thresholds."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.errors import DataError
from selforacle.monitors import load_monitor, make
from selforacle.sim.synthetic import road_frames
from selforacle.study.whitebox import ByDrivingModel
from selforacle.threshold import ConformalFit, PerRunConformalFit, conformal_fit

runs_of_scores = st.lists(st.lists(st.floats(-5, 5, allow_nan=False), min_size=2, max_size=80), min_size=1,
                          max_size=5)


def flatten(runs: list[list[float]]) -> tuple[np.ndarray, np.ndarray]:
    return (np.concatenate([np.asarray(r, dtype=float) for r in runs]),
            np.concatenate([np.full(len(r), i) for i, r in enumerate(runs)]))


@settings(max_examples=60, deadline=None)
@given(runs_of_scores, st.floats(0.001, 0.5))
def test_no_calibration_run_exceeds_epsilon(runs, eps):
    scores, groups = flatten(runs)
    fit = PerRunConformalFit.fit(scores, groups)
    theta = fit.threshold(eps)
    assert theta == max(ConformalFit.fit(r).threshold(eps) for r in runs)
    for r in runs:  # every run's in-sample share above theta is at most eps
        assert np.mean(np.asarray(r) > theta) <= eps + 1e-12
    assert fit.n == len(scores)
    assert fit.capped(eps) == any(ConformalFit.fit(r).capped(eps) for r in runs)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-5, 5, allow_nan=False), min_size=2, max_size=80), st.floats(0.001, 0.5))
def test_one_run_is_the_pooled_fit(scores, eps):
    s = np.asarray(scores)
    assert conformal_fit("conformal-per-run", s, np.zeros(len(s))).threshold(eps) == \
        ConformalFit.fit(s).threshold(eps)


def test_a_run_unlike_the_mixture_keeps_its_rate_only_per_run():
    rng = np.random.default_rng(0)
    low, high = rng.normal(0, 1, 2000), rng.normal(1, 1, 2000)  # two roads: the second scores higher
    scores, groups = np.concatenate([low, high]), np.repeat([0, 1], 2000)
    new_road = rng.normal(1, 1, 4000)  # a new road like the second
    pooled = ConformalFit.fit(scores).threshold(0.05)
    per_run = PerRunConformalFit.fit(scores, groups).threshold(0.05)
    assert np.mean(new_road > pooled) > 0.08  # the pooled threshold alarms on it far above epsilon
    assert np.mean(new_road > per_run) < 0.065  # the per-run one stays near epsilon


def test_refusals_and_nan_and_short_runs():
    with pytest.raises(DataError, match="run labels"):
        PerRunConformalFit.fit(np.arange(5.0), np.zeros(4))
    with pytest.raises(DataError, match="at least 2 finite"):
        PerRunConformalFit.fit(np.array([1.0, np.nan, 2.0]), np.array([0, 0, 1]))
    fit = PerRunConformalFit.fit(np.array([1.0, 2.0, np.nan, 5.0, 9.0]), np.array([0, 0, 0, 1, 2]))
    assert len(fit.runs) == 1 and fit.threshold(0.5) == 2.0  # runs of one finite score are left out
    assert "per run" in fit.describe()


def test_a_monitor_keeps_the_method_in_its_file_and_the_study_kind_follows_it(tmp_path):
    mc = make("mcdropout", driving_model="dave2", passes=4, calibration_split=0.5,
              threshold_method="conformal-per-run")
    frames = np.stack([mc.preprocess(f) for f in road_frames(60, seed=3)])
    mc.fit(frames)
    errors = np.concatenate([np.linspace(0.1, 1.0, 100), np.linspace(0.5, 3.0, 100)])
    mc._calibrate(errors, np.repeat([0, 1], 100))
    assert mc.threshold(0.05) == pytest.approx(PerRunConformalFit.fit(errors, np.repeat([0, 1], 100)).threshold(0.05))
    assert mc.threshold(0.05) > ConformalFit.fit(errors).threshold(0.05)
    mc.save(tmp_path / "m.pt")
    loaded = load_monitor(tmp_path / "m.pt")
    assert loaded.threshold_method_ == "conformal-per-run"
    assert loaded.threshold(0.05) == pytest.approx(mc.threshold(0.05))
    assert "per run" in loaded.info()["conformal"]
    # the study kind over per-run members is per run over all their runs: each member's 5% threshold is 1
    other = make("mcdropout", driving_model="epoch", passes=4, calibration_split=0.5,
                 threshold_method="conformal-per-run")
    other.fit(frames)
    other._calibrate(errors[::-1] * 2.0, np.repeat([0, 1, 2, 3], 50))
    kind = ByDrivingModel("mcdropout", {"dave2": loaded, "epoch": other})
    assert kind.threshold_method_ == "conformal-per-run"
    assert kind.threshold(0.05) == pytest.approx(1.0)
    assert "conformal-per-run" in kind.get_params()["threshold_method"]
