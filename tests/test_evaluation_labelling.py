"""Hand-made runs, one per labelling rule (window a=3, reaction r=2, healing h=4 unless said otherwise)."""

from __future__ import annotations

import numpy as np
import pytest

from selforacle.evaluation.labelling import label_windows
from selforacle.labels import episodes, healing_mask, label_run, score_windows


def mis(n: int, *frames: int | tuple[int, int]) -> np.ndarray:
    """Misbehaviour flags of length n: ints are single frames, (lo, hi) inclusive ranges."""
    m = np.zeros(n, dtype=int)
    for f in frames:
        lo, hi = (f, f) if isinstance(f, int) else f
        m[lo : hi + 1] = 1
    return m


def windows(m, a=3, r=2, h=4):
    lab = label_run(m, window=a, reaction=r, healing=h)
    return [("A" if an else "N", int(f), int(la)) for an, f, la in zip(lab.anomalous, lab.first, lab.last, strict=True)]


def test_episodes_are_maximal_runs():
    s, e = episodes(mis(12, (0, 1), 4, (7, 11)))
    assert s.tolist() == [0, 4, 7] and e.tolist() == [1, 4, 11]
    s, e = episodes(np.zeros(0))
    assert len(s) == len(e) == 0


def test_no_misbehaviour_tail_of_r_plus_a_excluded_and_remainder_at_start_left_out():
    # eligible 0..14 (n - r - a = 15); cut from 14 backwards: [12,14] [9,11] [6,8] [3,5] [0,2]
    assert windows(mis(20)) == [("N", 0, 2), ("N", 3, 5), ("N", 6, 8), ("N", 9, 11), ("N", 12, 14)]
    # eligible 0..15: remainder [0] at the segment's start is left out
    assert windows(mis(21)) == [("N", 1, 3), ("N", 4, 6), ("N", 7, 9), ("N", 10, 12), ("N", 13, 15)]
    # eligible 0..13: remainder [0,1] left out
    assert windows(mis(19))[0] == ("N", 2, 4)
    assert windows(mis(5)) == [] and windows(mis(7)) == []
    assert windows(mis(8)) == [("N", 0, 2)]


def test_episode_at_the_start_has_no_anomalous_window():
    # episode [0,1], healing 2..5, eligible 6..24: windows from 24 back, remainder [6] left out
    got = windows(mis(30, (0, 1)))
    assert got == [("N", 7, 9), ("N", 10, 12), ("N", 13, 15), ("N", 16, 18), ("N", 19, 21), ("N", 22, 24)]


def test_anomalous_window_needs_t_at_least_r_plus_a():
    # t_i = 5 = r + a: anomalous [0,2], reaction [3,4]
    assert windows(mis(20, 5))[0] == ("A", 0, 2)
    # t_i = 4 < r + a: no anomalous window, and [0,3] is never normal
    got = windows(mis(20, 4))
    assert all(k == "N" for k, _, _ in got) and min(f for _, f, _ in got) > 8


def test_anomalous_window_and_reaction_period_positions():
    m = mis(40, 20)
    got = windows(m)
    assert ("A", 15, 17) in got  # [t-r-a, t-r-1]
    # frames 15..19 (window + reaction), 20 (misbehaviour), 21..24 (healing) are never normal
    for kind, f, last in got:
        if kind == "N":
            assert last < 15 or f > 24


def test_healing_mask_is_u_plus_1_to_u_plus_h_clipped():
    assert np.flatnonzero(healing_mask(mis(20, 5), 4)).tolist() == [6, 7, 8, 9]
    assert np.flatnonzero(healing_mask(mis(8, 5), 4)).tolist() == [6, 7]  # clipped to n-1
    assert np.flatnonzero(healing_mask(mis(20, 5), 0)).tolist() == []


def test_healing_running_into_the_next_episode():
    m = mis(30, 10, (13, 14))
    # healing of [10,10] is 11..14 less misbehaviour = 11, 12; healing of [13,14] is 15..18
    assert np.flatnonzero(healing_mask(m, 4)).tolist() == [11, 12, 15, 16, 17, 18]
    got = windows(m)
    assert ("A", 5, 7) in got  # first episode: [5,9] clean
    assert [w for w in got if w[0] == "A"] == [("A", 5, 7)]  # second: [8,12] holds misbehaviour and healing


def test_anomalous_window_dropped_when_its_range_touches_healing():
    # episode [0,0] heals 1..4; an episode at 9 has range [4,8] which holds healing frame 4: no window
    assert [w for w in windows(mis(30, 0, 9)) if w[0] == "A"] == []
    # at 10 the range [5,9] is clean
    assert [w for w in windows(mis(30, 0, 10)) if w[0] == "A"] == [("A", 5, 7)]


def test_overlapping_reaction_periods():
    # h = 0: episodes at 10 and 13; ranges [5,9] and [8,12]; the second holds misbehaviour frame 10
    got = windows(mis(30, 10, 13), h=0)
    assert [w for w in got if w[0] == "A"] == [("A", 5, 7)]
    # frames 11 and 12 are neither misbehaviour nor healing but lie in [8,12]: never normal
    assert all(not (f <= 12 and last >= 11) for k, f, last in got if k == "N")
    # normal: [0,4] -> [2,4]; [14,24] (n - r - a = 25) -> [22,24] [19,21] [16,18], remainder 14,15 left out
    assert [w for w in got if w[0] == "N"] == [("N", 2, 4), ("N", 16, 18), ("N", 19, 21), ("N", 22, 24)]


def test_windows_never_overlap_and_are_sorted():
    rng = np.random.default_rng(1)
    m = (rng.random(3000) < 0.01).astype(int)
    lab = label_run(m)
    assert np.all(lab.first[1:] > lab.last[:-1])
    assert np.all(lab.last - lab.first == 29)
    for f, la in zip(lab.first, lab.last, strict=True):
        assert m[f : la + 1].sum() == 0


def test_window_score_is_max_of_defined_filtered_scores():
    lab = label_run(mis(11), window=3, reaction=0, healing=0)  # the last r + a = 3 frames are excluded
    assert lab.first.tolist() == [2, 5]
    s = np.array([9.0, 9.0, np.nan, 1.0, 3.0, np.nan, np.nan, np.nan, 7.0, 7.0, 7.0])
    got = score_windows(s, lab)
    assert got[0] == 3.0 and np.isnan(got[1])


def test_unscored_frames_and_window_without_score_left_out():
    m = mis(15)
    e = np.array([np.nan, 1.0, np.nan, np.nan, 5.0, np.nan, np.nan, np.nan, np.nan, np.nan, np.nan, 2.0]
                 + [9.0] * 3)
    # a=3, r=h=0 (last 3 excluded): windows [0,2] [3,5] [6,8] [9,11]
    # k=2 -> s = [nan, 1, 1, nan, 5, 5, nan, nan, nan, nan, nan, 2, ...]
    w = label_windows(m, e, window=3, reaction=0, healing=0, filter_k=2)
    assert w[["first_pos", "last_pos"]].values.tolist() == [[0, 2], [3, 5], [9, 11]]
    assert w["score"].tolist() == [1.0, 5.0, 2.0]
    # k=1: the window [0,2] has frame 1 scored (1.0); [6,8] still has no score
    w1 = label_windows(m, e, window=3, reaction=0, healing=0, filter_k=1)
    assert w1["first_pos"].tolist() == [0, 3, 9]


def test_frame_numbers_are_reported_beside_positions():
    frames = np.arange(100, 140, 2)  # gappy frame numbers: positions still count 0..n-1
    w = label_windows(mis(20, 10), np.ones(20), frames=frames, window=3, reaction=2, healing=4, run="r1")
    anom = w[w["kind"] == "anomalous"].iloc[0]
    assert (anom.first_pos, anom.last_pos, anom.first_frame, anom.last_frame) == (5, 7, 110, 114)
    assert set(w["run"]) == {"r1"}


def test_defaults_are_the_papers_30_50_60():
    m = mis(400, (200, 204))
    got = windows(m, a=30, r=50, h=60)
    assert ("A", 120, 149) in got
    # healing 205..264, tail 320..399: segment [265,319] gives one window [290,319]
    assert got[-1] == ("N", 290, 319) and ("N", 260, 289) not in got


@pytest.mark.parametrize("kw", [{"window": 0}, {"reaction": -1}, {"healing": -1}, {"window": 2.5}])
def test_bad_parameters_raise(kw):
    with pytest.raises(ValueError):
        label_run(mis(10), **kw)
    with pytest.raises(ValueError):
        label_windows(mis(10), np.ones(10), filter_k=0)
