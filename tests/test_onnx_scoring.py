"""Batched scoring on onnxruntime (`monitors.onnx_scoring`): the same scores as torch, or a clear refusal."""

from __future__ import annotations

import numpy as np
import pytest

from selforacle.errors import DataError
from selforacle.monitors import make
from selforacle.monitors.onnx_scoring import OnnxModule, onnx_scoring, with_scoring_runtime
from selforacle.sim.synthetic import road_frames


def fitted(kind: str, **params):
    m = make(kind, epochs=1, batch_size=32, **params)
    frames = np.stack([m.preprocess(f) for f in road_frames(60, seed=3)])
    return m.fit(frames), frames


@pytest.mark.parametrize(("kind", "params", "fused"), [
    ("sae", {"hidden": 8}, True),
    ("cae", {}, True),
    ("vae", {}, True),
    ("sae", {"scoring": "hgradient+anisotropy", "tails": "both", "hidden": 8}, False),
    ("lstm", {}, False),
])
def test_onnx_scores_equal_torch(kind, params, fused):
    m, frames = fitted(kind, **params)
    expected = m.score_selected(frames)
    assert with_scoring_runtime(m, "onnx") is m and m.scoring_runtime_ == "onnx"
    got = m.score_selected(frames)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    ok = ~np.isnan(expected)
    np.testing.assert_allclose(got[ok], expected[ok], rtol=1e-4)
    if fused:  # the plain MSE: one fused graph, the network itself untouched
        assert m.error_graph_ is not None and not isinstance(m.net_, OnnxModule)
    else:
        assert m.error_graph_ is None
        swapped = [m.net_.encoder, m.net_.decoder] if kind == "lstm" else [m.net_]
        assert all(isinstance(part, OnnxModule) for part in swapped)


def test_torch_runtime_and_kinds_without_parts_are_unchanged():
    m, frames = fitted("sae", hidden=8)
    assert with_scoring_runtime(m, "torch") is m and m.error_graph_ is None

    class NoParts:  # a kind that declares no network for onnxruntime (the base Monitor's default)
        kind = "opaque"

        def onnx_parts(self) -> dict:
            return {}

    opaque = NoParts()
    assert onnx_scoring(opaque) is opaque
    with pytest.raises(DataError, match="unknown runtime"):
        with_scoring_runtime(m, "gpu")


def test_a_disagreeing_graph_is_refused_and_the_monitor_restored(monkeypatch):
    from selforacle.monitors import export

    m, frames = fitted("sae", hidden=8)
    expected = m.score_selected(frames)
    monkeypatch.setattr(export.OnnxErrors, "__call__", lambda self, x: np.ones(len(x)))
    with pytest.raises(DataError, match="differ from torch"):
        onnx_scoring(m)
    assert m.error_graph_ is None
    np.testing.assert_array_equal(m.score_selected(frames), expected)


def test_missing_onnxruntime_is_a_clear_error(monkeypatch):
    import sys

    m, _ = fitted("sae", hidden=8)
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(DataError, match=r"selforacle\[export\]"):
        with_scoring_runtime(m, "onnx")
    assert with_scoring_runtime(m, "auto") is m and m.error_graph_ is None  # auto falls back to torch


def test_the_closed_loop_monitor_scores_online_on_the_offline_runtime():
    """The study's closed loop watches with the networks its offline scoring ran (`on_scoring_runtime`): the
    online oracle's losses equal the onnx-scored offline ones, and a monitor already set up is not exported
    again."""
    import copy

    from selforacle.oracle import OnlineOracle
    from selforacle.study.online import on_scoring_runtime

    m, _ = fitted("sae", hidden=8)
    raw = road_frames(12, seed=9)
    offline = with_scoring_runtime(copy.deepcopy(m), "onnx").score_selected(np.stack([m.preprocess(f) for f in raw]))
    torch_online = [OnlineOracle(m).step(f).loss for f in raw[:1]]
    assert on_scoring_runtime(m, "onnx") is m and m.scoring_runtime_ == "onnx"
    graph = m.error_graph_
    assert on_scoring_runtime(m, "onnx").error_graph_ is graph  # set up once
    oracle = OnlineOracle(m)
    online = np.array([oracle.step(f).loss for f in raw])
    np.testing.assert_allclose(online, offline, rtol=1e-5)
    assert torch_online[0] == pytest.approx(online[0], rel=1e-3)


def test_a_monitor_made_of_parts_has_each_part_set_up():
    from selforacle.study.online import on_scoring_runtime
    from selforacle.study.whitebox import MadeOfParts

    class Pair(MadeOfParts):  # an online monitor made of others, as a combination is
        def __init__(self, parts):
            self.parts = parts

        def online_parts(self):
            return self.parts

    sae, _ = fitted("sae", hidden=8)
    lstm, _ = fitted("lstm")
    pair = Pair([sae, lstm])
    assert on_scoring_runtime(pair, "onnx") is pair
    assert sae.scoring_runtime_ == "onnx" and lstm.scoring_runtime_ == "onnx"
    assert getattr(pair, "scoring_runtime_", None) is None  # nothing of its own to run on onnxruntime
