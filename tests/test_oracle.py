import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.filters import CausalMean, causal_mean
from selforacle.oracle import OnlineOracle

errors = st.lists(st.one_of(st.floats(0.0, 10.0), st.just(math.nan)), min_size=0, max_size=80)


@settings(max_examples=200, deadline=None)
@given(e=errors, k=st.integers(1, 15))
def test_causal_mean_matches_definition(e, k):
    out = causal_mean(np.array(e, dtype=float), k)
    for t in range(len(e)):
        window = [v for v in e[max(0, t - k + 1): t + 1] if not math.isnan(v)]
        if window:
            assert out[t] == pytest.approx(sum(window) / len(window), rel=1e-9, abs=1e-12)
        else:
            assert math.isnan(out[t])


@settings(max_examples=100, deadline=None)
@given(e=errors, k=st.integers(1, 15))
def test_streaming_filter_equals_batch(e, k):
    f = CausalMean(k)
    streamed = np.array([f.push(v) for v in e])
    np.testing.assert_allclose(streamed, causal_mean(np.array(e, dtype=float), k), rtol=1e-9, equal_nan=True)


def test_filter_smooths_single_frame_outlier():
    e = np.full(20, 1.0)
    e[10] = 9.0
    s = causal_mean(e, 4)
    assert s[10] == pytest.approx(3.0)
    assert s.max() < e.max()
    with pytest.raises(ValueError):
        causal_mean(e, 0)


class FakeStream:
    def __init__(self, values):
        self.values = iter(values)

    def push(self, frame):
        return next(self.values)


class FakeMonitor:
    """theta(eps) = 1/eps so that theta(0.1)=10 (alarm), theta(0.5)=2... warning at 10x epsilon."""

    filter_k_ = 1
    reads_telemetry = False

    def __init__(self, values):
        self.values = values

    def threshold(self, eps):
        return {0.05: 10.0, 0.5: 5.0}[round(eps, 6)]

    def stream(self):
        return FakeStream(self.values)


def test_oracle_states_and_one_healing_call_per_episode():
    # normal, warning, alarm, flicker around theta (still one episode), long calm, then a new alarm
    values = [1, 6, 11, 9, 12, 9, 11] + [1] * 5 + [11]
    calls = []
    oracle = OnlineOracle(FakeMonitor(values), epsilon=0.05, warning_epsilon=0.5, healing_frames=4,
                          on_alarm=calls.append)
    states = [oracle.step(np.zeros((4, 4, 3), np.uint8)).state for _ in values]
    assert states[:3] == ["normal", "warning", "alarm"]
    assert states[3] == "warning"
    assert len(calls) == 2  # the flicker did not fire healing again; the later alarm did
    assert oracle.episodes == 2


def test_oracle_undefined_score_is_normal_and_confidence():
    oracle = OnlineOracle(FakeMonitor([None, 11]), epsilon=0.05, warning_epsilon=0.5)
    first = oracle.step(np.zeros((4, 4, 3), np.uint8))
    assert first.score is None and first.state == "normal" and first.confidence == 1
    second = oracle.step(np.zeros((4, 4, 3), np.uint8))
    assert second.alarm and second.confidence == -1
