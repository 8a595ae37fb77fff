import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from selforacle.errors import DataError
from selforacle.threshold import check_epsilon, fit_gamma


@settings(max_examples=60, deadline=None)
@given(
    shape=st.floats(0.3, 200.0),
    scale=st.floats(1e-5, 10.0),
    n=st.integers(20, 400),
    seed=st.integers(0, 2**31 - 1),
)
def test_gamma_mle_matches_scipy(shape, scale, n, seed):
    e = stats.gamma.rvs(shape, scale=scale, size=n, random_state=np.random.default_rng(seed))
    e = e[e > 0]
    if len(e) < 2 or np.ptp(e) == 0:
        return
    fit = fit_gamma(e)
    ref_shape, _, ref_scale = stats.gamma.fit(e, floc=0)
    # Both maximise the same likelihood; ours is the exact root, scipy's an optimiser's answer.
    assert fit.shape == pytest.approx(ref_shape, rel=1e-3)
    assert fit.scale == pytest.approx(ref_scale, rel=1e-3)
    ll_ours = stats.gamma.logpdf(e, fit.shape, scale=fit.scale).sum()
    ll_ref = stats.gamma.logpdf(e, ref_shape, scale=ref_scale).sum()
    assert ll_ours >= ll_ref - 1e-6 * abs(ll_ref)
    assert fit.scale * fit.shape == pytest.approx(e.mean(), rel=1e-9)  # the rate equation


@settings(max_examples=40, deadline=None)
@given(eps=st.floats(1e-4, 0.5), shape=st.floats(1.0, 50.0), scale=st.floats(1e-3, 2.0))
def test_threshold_is_upper_quantile(eps, shape, scale):
    rng = np.random.default_rng(0)
    e = stats.gamma.rvs(shape, scale=scale, size=300, random_state=rng)
    fit = fit_gamma(e)
    theta = fit.threshold(eps)
    assert stats.gamma.sf(theta, fit.shape, scale=fit.scale) == pytest.approx(eps, rel=1e-6)


def test_large_sample_recovers_parameters_and_good_ks():
    e = stats.gamma.rvs(15, scale=1 / 392, size=20000, random_state=np.random.default_rng(3))
    fit = fit_gamma(e)
    assert fit.shape == pytest.approx(15, rel=0.05)
    assert fit.rate == pytest.approx(392, rel=0.05)
    assert fit.ks_statistic < 0.02
    assert "good fit" in fit.describe()


def test_ks_flags_a_poor_fit():
    e = np.concatenate([np.full(500, 1.0), np.full(500, 10.0)]) + np.linspace(0, 0.01, 1000)
    assert fit_gamma(e).ks_statistic > 0.1


@pytest.mark.parametrize("bad", [[1.0], [1.0, math.nan, 2.0], [1.0, math.inf], [0.0, 1.0], [-1.0, 2.0], [2.0, 2.0]])
def test_bad_errors_are_refused(bad):
    with pytest.raises(DataError):
        fit_gamma(bad)


@pytest.mark.parametrize("eps", [0.0, 1.0, -0.1, math.nan])
def test_bad_epsilon(eps):
    with pytest.raises(DataError):
        check_epsilon(eps)
