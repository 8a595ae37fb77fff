"""The bootstrap's AUCs of a resample, computed from one sort of the whole window table with each window weighted
by how often it was drawn, equal those of the resample itself bit for bit, under every protocol."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.evaluation.protocols import PROTOCOLS, protocol_auc_arrays
from selforacle.evaluation.resampled_aucs import ResampledAUCs


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 120), st.integers(1, 8), st.integers(0, 10**6), st.sampled_from(PROTOCOLS))
def test_a_resample_scores_as_the_weighted_table(n, levels, seed, protocol):
    rng = np.random.default_rng(seed)
    score = rng.integers(0, levels, n) / levels + (rng.random(n) if levels > 6 else 0.0)  # ties when levels is low
    anomalous = rng.random(n) < rng.random()
    prev = np.where(rng.random(n) < 0.5, rng.integers(0, levels, n) / levels, np.nan)
    prev[anomalous] = np.nan
    statistic = ResampledAUCs(protocol, score, anomalous, prev)
    for _ in range(5):
        i = rng.integers(0, n, int(rng.integers(0, 2 * n + 1)))
        expected = protocol_auc_arrays(protocol, score[i], anomalous[i], prev[i])
        assert statistic(i) == expected


def test_the_weights_count_a_window_drawn_twice_twice():
    score, anomalous = np.array([0.1, 0.9, 0.5, 0.3]), np.array([False, True, False, True])
    statistic = ResampledAUCs("strict", score, anomalous, np.full(4, np.nan))
    twice = np.array([0, 0, 1, 2, 3, 3])
    assert statistic(twice) == protocol_auc_arrays("strict", score[twice], anomalous[twice], np.full(6, np.nan))
    assert statistic(twice) != statistic(np.arange(4))
