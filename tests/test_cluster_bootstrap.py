"""The road-level (cluster) bootstrap: resamples of whole tracks against a hand enumeration, whole clusters in
every resample, no interval with one track, and the road-level cells and report text beside the run-level ones."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.evaluation.bootstrap import cluster_bootstrap_ci, group_members, resample_items

#: Three tracks of 1, 2 and 3 items, every item of a track worth the track's value.
SIZES, VALUES = {"A": 1, "B": 2, "C": 3}, {"A": 0.0, "B": 3.0, "C": 6.0}


def _items() -> tuple[np.ndarray, np.ndarray]:
    tracks = np.array(["B", "C", "A", "C", "B", "C"])  # interleaved: a track's items need not be adjacent
    return tracks, np.array([VALUES[t] for t in tracks])


def test_pooled_means_of_the_27_ordered_resamples_by_hand():
    # The 10 distinct resamples (sum of size x value over the drawn tracks / their items) and their ordered counts.
    by_hand = {0.0: 1, 3.0: 1, 6.0: 1, 6 / 4: 3, 18 / 5: 3, 12 / 5: 3, 36 / 7: 3, 30 / 7: 3, 42 / 8: 3, 24 / 6: 6}
    enumerated: dict[float, int] = {}
    for drawn in itertools.product(SIZES, repeat=3):
        mean = sum(SIZES[t] * VALUES[t] for t in drawn) / sum(SIZES[t] for t in drawn)
        key = next(v for v in by_hand if math.isclose(v, mean))
        enumerated[key] = enumerated.get(key, 0) + 1
    assert enumerated == by_hand and sum(by_hand.values()) == 27

    tracks, value = _items()
    seen: list[float] = []

    def stat(idx: np.ndarray) -> tuple[float]:
        seen.append(float(value[idx].mean()))
        return (seen[-1],)

    # At level 0.8 the 10% quantile lies inside the atom 1.5 (CDF 1/27 to 4/27) and the 90% quantile inside the
    # atom 5.25 (CDF 23/27 to 26/27), each at least 0.048 from an atom's edge: 5,000 resamples land there.
    [(lo, hi)] = cluster_bootstrap_ci(tracks, stat, resamples=5000, level=0.8, seed=1)
    assert (lo, hi) == pytest.approx((1.5, 5.25))
    assert all(any(math.isclose(s, v) for v in by_hand) for s in seen)  # only the hand-enumerated values
    assert len({round(s, 9) for s in seen}) == 10  # and every one of them
    shares = pd.Series(np.round(seen, 9)).value_counts(normalize=True)
    for v, count in by_hand.items():
        assert shares[round(v, 9)] == pytest.approx(count / 27, abs=0.02)


def test_each_resample_holds_whole_tracks_and_the_same_seed_the_same_interval():
    tracks, value = _items()

    def stat(idx: np.ndarray) -> tuple[float, None]:
        drawn = pd.Series(tracks[idx]).value_counts()
        assert all(count % SIZES[t] == 0 for t, count in drawn.items())  # whole tracks only
        assert sum(count // SIZES[t] for t, count in drawn.items()) == 3  # as many tracks as there are
        return float(value[idx].mean()), None

    ci = cluster_bootstrap_ci(tracks, stat, resamples=200, seed=4)
    assert ci[1] is None and 0.0 <= ci[0][0] <= ci[0][1] <= 6.0
    assert cluster_bootstrap_ci(tracks, stat, resamples=200, seed=4) == ci
    with pytest.raises(ValueError):
        cluster_bootstrap_ci(tracks, stat, level=1.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 5), min_size=1, max_size=40), st.integers(0, 2**16))
def test_every_resample_is_whole_clusters_each_item_as_often_as_its_cluster_was_drawn(labels, seed):
    labels = np.array(labels)
    clusters = np.unique(labels)
    calls: list[np.ndarray] = []

    def stat(idx: np.ndarray) -> tuple[float]:
        calls.append(idx)
        return (float(len(idx)),)

    ci = cluster_bootstrap_ci(labels, stat, resamples=5, seed=seed)
    if len(clusters) < 2:
        assert ci == [None]
        return
    assert len(calls) == 5 and ci[0] is not None
    for idx in calls:
        times = np.bincount(idx, minlength=len(labels))
        drawn = 0
        for c in clusters:
            members = times[labels == c]
            assert (members == members[0]).all()  # every item of a cluster as often as the others
            drawn += int(members[0])
        assert drawn == len(clusters)


def test_members_and_resample_items_are_what_both_bootstraps_share():
    members = group_members(["r", "s", "r", "t"])
    assert [m.tolist() for m in members] == [[0, 2], [1], [3]]
    assert resample_items(members, np.array([2, 0, 0])).tolist() == [3, 0, 2, 0, 2]
    assert group_members([]) == [] and cluster_bootstrap_ci([], lambda i: (0.0,)) == []


def test_one_track_gives_no_road_level_interval():
    calls = []
    ci = cluster_bootstrap_ci(["lake"] * 6, lambda i: calls.append(i) or (1.0, 2.0))
    assert ci == [None, None] and len(calls) == 1  # called once, for how many values it returns


def _windows(tracks: list[str], condition: str, runs: int, p_anom: float, rng) -> pd.DataFrame:
    from selforacle.labels import WINDOW_COLUMNS

    rows = []
    for track in tracks:
        for r in range(runs):
            for i in range(20):
                kind = "anomalous" if rng.random() < p_anom else "normal"
                rows.append((f"dave2/{track}/{condition}/{r}", kind, 3 * i, 3 * i + 2, 3 * i, 3 * i + 2,
                             rng.random() + i / 20 + (kind == "anomalous")))
    return pd.DataFrame(rows, columns=list(WINDOW_COLUMNS))


def test_protocol_cells_give_the_road_level_interval_beside_the_run_level_one():
    from selforacle.evaluation.protocol_tables import protocol_cells, run_tracks, window_tracks
    from selforacle.report.summary import protocol_lines
    from selforacle.report.tables import ONE_ROAD, ROAD_HEAD, protocol_table_markdown, road_cell

    rng = np.random.default_rng(0)
    u = _windows(["lake", "jungle", "mountain"], "fog", 2, 0.15, rng)
    n = _windows(["lake", "jungle", "mountain"], "nominal", 1, 0.0, rng)
    tracks = run_tracks(*(pd.DataFrame({"run": w["run"], "track": w["run"].str.split("/").str[1]}) for w in (u, n)))
    cells = protocol_cells(u, n, {0.05: 1.2}, tracks=tracks)
    for p in ("strict", "paper", "nominal"):
        assert cells[f"{p}/roads"] == 3
        for key in ("auc_roc", "auc_prc"):
            assert 0.0 <= cells[f"{p}/{key}_road_lo"] <= cells[f"{p}/{key}_road_hi"] <= 1.0
            assert cells[f"{p}/{key}_lo"] is not None  # the run-level interval stays
    assert protocol_cells(u, n, {0.05: 1.2}, tracks=tracks) == cells  # seeded
    with pytest.raises(ValueError, match="no track known"):
        window_tracks(u, {})

    row = {"scope": "total", "monitor": "SAE", **cells}
    table = protocol_table_markdown([row], "strict")
    assert ROAD_HEAD in table.splitlines()[0]
    assert f"[{cells['strict/auc_prc_road_lo']:.2f}, {cells['strict/auc_prc_road_hi']:.2f}]; " in road_cell(row, "strict")
    (line,) = protocol_lines([row], ["strict"])
    assert "resampling runs" in line and f"[{cells['strict/auc_prc_road_lo']:.2f}, " in line
    assert "resampling roads" in line

    lake = {r: t for r, t in tracks.items() if t == "lake"}
    one = protocol_cells(u[u["run"].isin(lake)], n[n["run"].isin(lake)], {0.05: 1.2}, tracks=lake)
    assert one["strict/roads"] == 1 and one["strict/auc_prc_road_lo"] is None and one["strict/auc_prc_lo"] is not None
    one_row = {"scope": "total", "monitor": "SAE", **one}
    assert road_cell(one_row, "strict") == ONE_ROAD and ONE_ROAD in protocol_table_markdown([one_row], "strict")
    assert "no road-level interval (one road)" in protocol_lines([one_row], ["strict"])[0]
    assert protocol_cells(u, None, {0.05: 1.2})["strict/roads"] is None  # no tracks given: no road-level cells
