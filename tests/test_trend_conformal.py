"""The trend filter (batch and streaming agree, causal, its definition) and the conformal threshold."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.filters import Trend, causal_mean, trend
from selforacle.monitors import load_monitor, make
from selforacle.threshold import ConformalFit, conformal_rank

values = st.lists(st.one_of(st.floats(0, 10, allow_nan=False), st.just(math.nan)), min_size=0, max_size=60)


@settings(max_examples=60, deadline=None)
@given(values, st.integers(1, 5), st.integers(1, 8), st.integers(1, 4))
def test_streaming_trend_matches_batch(errors, k, horizon, window):
    batch = trend(np.array(errors, dtype=float), k, horizon, window)
    stream = Trend(k, horizon, window)
    online = [stream.push(e) for e in errors]
    np.testing.assert_allclose(online, batch, equal_nan=True, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(values, st.integers(1, 5), st.integers(1, 8), st.integers(1, 4), st.integers(0, 59))
def test_trend_is_causal(errors, k, horizon, window, t):
    e = np.array(errors, dtype=float)
    if t >= len(e):
        return
    changed = e.copy()
    changed[t + 1:] = 99.0
    np.testing.assert_allclose(trend(e, k, horizon, window)[: t + 1], trend(changed, k, horizon, window)[: t + 1],
                               equal_nan=True)


def test_trend_definition_on_a_ramp():
    e = np.arange(200, dtype=float)
    d = trend(e, 12, 60, 10)
    f = causal_mean(e, 12)
    t = 150
    assert d[t] == pytest.approx(f[t - 9:t + 1].mean() - f[t - 69:t - 59].mean())
    assert d[t] == pytest.approx(60.0)
    assert np.isnan(d[:60]).all() and np.isfinite(d[60:]).all()
    assert (trend(e[::-1].copy(), 12, 60, 10)[80:] < 0).all()  # a falling error has a negative trend


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-5, 5, allow_nan=False), min_size=2, max_size=200), st.floats(0.001, 0.5))
def test_conformal_threshold_is_the_corrected_rank(scores, eps):
    fit = ConformalFit.fit(scores)
    n = len(scores)
    rank = math.ceil((n + 1) * (1 - eps) - 1e-9)
    assert conformal_rank(n, eps) == rank
    theta = fit.threshold(eps)
    assert theta == sorted(scores)[min(rank, n) - 1]
    # at most a fraction eps of the calibration scores exceed theta (finite-sample guarantee's in-sample form)
    assert np.mean(np.array(scores) > theta) <= eps + 1e-12
    assert fit.capped(eps) == (rank > n)


def test_conformal_covers_new_nominal_scores():
    rng = np.random.default_rng(0)
    misses = []
    for _ in range(200):
        cal, new = rng.lognormal(size=99), rng.lognormal(size=1)
        misses.append(new[0] > ConformalFit.fit(cal).threshold(0.1))
    assert np.mean(misses) <= 0.1 + 0.05  # marginal rate <= epsilon (up to sampling noise over 200 draws)


def test_trend_monitor_end_to_end(tmp_path):
    from selforacle.sim.synthetic import road_frames

    m = make("sae", epochs=1, filter="trend", trend_horizon=8, calibration_split=0.5)
    raw = road_frames(80, seed=2)
    frames = np.stack([m.preprocess(f) for f in raw])
    m.fit(frames)
    assert m.threshold_method_ == "conformal" and m.filter_k_ == 1
    s = m.score(frames)
    assert np.isnan(s[:8]).all() and np.isfinite(s[8 + m.smooth_k_:]).all()
    assert m.threshold(0.05) == m.conformal_.threshold(0.05)
    m.save(tmp_path / "t.pt")
    loaded = load_monitor(tmp_path / "t.pt")
    np.testing.assert_allclose(loaded.score(frames), s, equal_nan=True, rtol=1e-6)
    assert loaded.threshold(0.05) == pytest.approx(m.threshold(0.05))
    stream = loaded.stream()
    online = [stream.push(f) for f in raw[:20]]
    for o, b in zip(online, loaded.score(frames[:20]), strict=True):
        assert (o is None) == bool(np.isnan(b))
        if o is not None:
            assert o == pytest.approx(b, rel=1e-4, abs=1e-9)
    mean = loaded.with_filter("mean")
    assert mean.threshold_method_ == "gamma" and mean.filter_k_ == m.smooth_k_
    gamma = mean.with_filter("mean", threshold_method="gamma")
    gamma._calibrate(np.linspace(-1.0, 3.0, 50), np.zeros(50, dtype=int))  # scores reaching below 0, like trends
    assert gamma.gamma_shift_ > 1.0  # the gamma is fitted on a scale shifted above 0 ...
    assert gamma.threshold(0.05) == pytest.approx(gamma.gamma_.threshold(0.05) - gamma.gamma_shift_)  # ... and back
    assert "fitted to scores +" in gamma.info()["gamma_fit"]
