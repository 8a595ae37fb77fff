"""The restart rule: a restart begins a new stream for every monitor, online (the oracle reset by the controller)
and offline (`restart_segments`: the scorers' groups, the evaluation's filter), so the two agree frame by frame."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.data.recordings import load_frames, read_recording
from selforacle.filters import CausalMean, causal_mean, stream_bounds
from selforacle.jpeg import decode_jpeg
from selforacle.monitors import make
from selforacle.monitors.pipeline import score_recording
from selforacle.oracle import OnlineOracle
from selforacle.restarts import filtered, restart_segments
from selforacle.sim.synthetic import CORRUPTIONS, road_frames, write_recording

flags = st.lists(st.booleans(), max_size=60).map(lambda v: np.array(v, dtype=int))


@settings(max_examples=200, deadline=None)
@given(flags)
def test_a_new_stream_begins_at_each_restart_frame(mis):
    streams = restart_segments(mis)
    assert len(streams) == len(mis) and (np.diff(streams) >= 0).all()
    starts = [a for a, _ in stream_bounds(streams)][1:]
    restarts = [t for t in range(1, len(mis) - 1) if mis[t] and not mis[t + 1]]  # last flagged frame, more after
    assert starts == restarts


@settings(max_examples=200, deadline=None)
@given(flags, st.integers(1, 6), st.integers(0, 10**6))
def test_the_filter_begins_again_like_the_online_one(mis, k, seed):
    loss = np.random.default_rng(seed).normal(size=len(mis))
    loss[np.random.default_rng(seed + 1).random(len(mis)) < 0.2] = np.nan
    streams = restart_segments(mis)
    online, f = [], CausalMean(k)
    for t, value in enumerate(loss):
        if t and streams[t] != streams[t - 1]:
            f.reset()
        online.append(f.push(value))
    np.testing.assert_allclose(filtered(loss, k, mis), np.array(online), equal_nan=True)
    if not mis.any():
        np.testing.assert_allclose(filtered(loss, k, mis), causal_mean(loss, k), equal_nan=True)


@settings(max_examples=200, deadline=None)
@given(flags, st.integers(1, 24), st.integers(0, 10**6))
def test_the_streamed_filter_equals_each_stream_filtered_apart_bit_for_bit(mis, k, seed):
    loss = np.random.default_rng(seed).gamma(2.0, 0.1, size=len(mis)) * 10.0 ** np.random.default_rng(seed).integers(
        -6, 6, size=len(mis))
    loss[np.random.default_rng(seed + 1).random(len(mis)) < 0.2] = np.nan
    streams = restart_segments(mis)
    apart = [causal_mean(loss[a:b], k) for a, b in stream_bounds(streams)]
    expected = np.concatenate(apart) if apart else np.zeros(0)
    assert np.array_equal(causal_mean(loss, k, streams), expected, equal_nan=True)


@pytest.fixture(scope="module")
def restarted_recording(tmp_path_factory):
    """A recording whose frames turn foggy three times, each time flagged and followed by a restart."""
    frames = road_frames(140, seed=7)
    mis = np.zeros(len(frames), dtype=int)
    for start in (30, 70, 105):
        frames[start:start + 6] = CORRUPTIONS["fog"](frames[start:start + 6], 0.8)
        mis[start:start + 6] = 1
    root = tmp_path_factory.mktemp("restart") / "run"
    write_recording(root, frames, misbehaviour=mis)
    assert restart_segments(mis)[-1] == 3
    return root


def online_values(monitor, root, epsilon=0.05):
    """The oracle stepped over the recording's decoded frames, reset at each restart as the controller does."""
    rec = read_recording(root)
    streams = restart_segments(rec.log["misbehaviour"].to_numpy())
    oracle = OnlineOracle(monitor, epsilon)
    losses, scores, alarms = [], [], []
    for t, path in enumerate(rec.log["center"]):
        if t and streams[t] != streams[t - 1]:
            oracle.reset()
        step = oracle.step(decode_jpeg(str(root / path)))
        losses.append(math.nan if step.loss is None else step.loss)
        scores.append(math.nan if step.score is None else step.score)
        alarms.append(int(step.alarm))
    return np.array(losses), np.array(scores), np.array(alarms)


@pytest.mark.parametrize("kind, params", [("sae", {}), ("lstm", {}), ("sae-anisotropy", {}),
                                          ("sae", {"filter": "trend", "trend_horizon": 12})])
def test_online_equals_offline_with_restarts(kind, params, restarted_recording):
    nominal = road_frames(150, seed=4)
    m = make(kind, epochs=2, batch_size=32, seed=0, **params)
    m.fit(np.stack([m.preprocess(f) for f in nominal]))
    table, _ = score_recording(m, restarted_recording)
    loss, score, alarm = online_values(m, restarted_recording)
    offline = table["loss"].to_numpy()
    assert (np.isnan(offline) == np.isnan(loss)).all()  # the same frames unscored (an LSTM's after each restart)
    if kind == "lstm":
        assert np.isnan(offline[[35, 36, 75, 110]]).all()  # its history begins again at each restart frame
    ok = np.isfinite(offline)
    np.testing.assert_allclose(loss[ok], offline[ok], rtol=1e-3)
    np.testing.assert_allclose(score, table["score"].to_numpy(), rtol=1e-3, equal_nan=True)
    assert (alarm == table["alarm"].to_numpy()).mean() >= 0.995


def test_offline_scoring_decodes_the_frames_the_oracle_saw(restarted_recording):
    rec = read_recording(restarted_recording)
    frames, _, _ = load_frames(rec)
    np.testing.assert_array_equal(frames[0], decode_jpeg(str(restarted_recording / rec.log["center"].iloc[0])))
