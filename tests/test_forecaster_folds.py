"""The forecaster's cross-fit folds: for every grid, no scored run was trained or calibrated on, nor shares a
track (leave one track out) or a condition (leave one condition out) with a training run."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.errors import DataError
from selforacle.monitors.forecaster import (
    FRESH,
    MAX_FOLDS,
    Fold,
    StudyRun,
    check_fold,
    folds,
    provenance,
    track_groups,
)

CONDITIONS = ("nominal", "rain", "snow", "fog", "daynight", "speed", "delay")


def grid(models, tracks, conditions) -> list[StudyRun]:
    return [StudyRun(f"{m}-{t}-{c}", i, m, t, c, f"/x/{m}-{t}-{c}")
            for i, (m, t, c) in enumerate((m, t, c) for m in models for t in tracks for c in conditions)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.sampled_from(["dave2", "epoch", "chauffeur"]), min_size=1, max_size=3, unique=True),
       st.lists(st.sampled_from(["lake", "jungle", "mountain"]), min_size=2, max_size=3, unique=True),
       st.lists(st.sampled_from(CONDITIONS[1:]), min_size=2, max_size=6, unique=True))
def test_folds_never_overlap(models, tracks, conditions):
    runs = grid(models, tracks, ("nominal", *conditions))
    by_name = {r.name: r for r in runs}
    for scheme, key in (("track", "track"), ("condition", "condition")):
        made = folds(runs, scheme)
        scored = [n for f in made for n in f.test]
        assert len(scored) == len(set(scored))  # each run is scored by one forecaster only
        if scheme == "track":
            assert set(scored) == set(by_name)  # every run, nominal ones included, is scored once
        for f in made:
            seen = set(f.train) | set(f.nominal)
            assert not seen & set(f.test)
            assert {getattr(by_name[n], key) for n in f.train}.isdisjoint({getattr(by_name[n], key) for n in f.test})
            assert {by_name[n].model for n in (*seen, *f.test)} == {f.model}
            assert f.nominal and all(by_name[n].condition == "nominal" for n in f.nominal)
            assert all(by_name[n].condition != "nominal" for n in f.train)
            if scheme == "track":
                assert {by_name[n].track for n in seen}.isdisjoint({by_name[n].track for n in f.test})
        assert len(provenance(made)) == len(made)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 14), st.integers(0, 4), st.lists(st.sampled_from(CONDITIONS[1:]), min_size=1, max_size=3,
                                                     unique=True))
def test_fresh_roads_are_never_fitted_on_and_many_tracks_give_k_folds(n_train, n_fresh, conditions):
    train = [f"road:{i}" for i in range(n_train)]
    fresh = [f"road:{100 + i}" for i in range(n_fresh)]
    runs = grid(["dave2", "epoch"], [*train, *fresh], ("nominal", *conditions))
    by_name = {r.name: r for r in runs}
    made = folds(runs, "track", fresh=fresh)
    seen_tracks = {by_name[n].track for f in made for n in (*f.train, *f.nominal)}
    assert seen_tracks.isdisjoint(fresh)  # no fold learns from or calibrates on a fresh road
    scored = [n for f in made for n in f.test]
    assert sorted(scored) == sorted(by_name)  # every run, fresh ones included, scored exactly once
    for f in made:
        check_fold(f, runs)
        assert {by_name[n].track for n in (*f.train, *f.nominal)}.isdisjoint({by_name[n].track for n in f.test})
    per_model = [f for f in made if f.model == "dave2" and f.held_out != FRESH]
    assert len(per_model) == min(n_train, MAX_FOLDS)
    assert [f.held_out == FRESH for f in made if f.model == "dave2"].count(True) == (1 if fresh else 0)
    groups = track_groups(train)
    assert sorted(t for g in groups for t in g) == sorted(train)  # the groups partition the training tracks


@settings(max_examples=40, deadline=None)
@given(st.lists(st.sampled_from(["lake", "jungle", "mountain", "road:1", "road:2"]), min_size=1, max_size=5,
                unique=True),
       st.booleans(), st.lists(st.sampled_from(CONDITIONS[1:]), min_size=1, max_size=3, unique=True))
def test_another_study_s_runs_train_only_folds_that_score_none_of_their_tracks(theirs, with_fresh, conditions):
    own = grid(["dave2", "epoch"], ["lake", "jungle", "mountain"], ("nominal", *conditions))
    fresh = ["road:9"] if with_fresh else []
    own += grid(["dave2"], fresh, ("nominal", *conditions))
    extra = [StudyRun(f"other/{r.name}", 1000 + r.setting_id, r.model, r.track, r.condition, r.recording)
             for r in grid(["dave2", "chauffeur"], [*theirs, *fresh], ("nominal", *conditions))]
    made = folds(own, "track", ["dave2", "epoch"], fresh=fresh, extra=extra)
    by_name = {r.name: r for r in (*own, *extra)}
    assert sorted(n for f in made for n in f.test) == sorted(r.name for r in own)  # only own runs are scored
    for f in made:
        seen = [by_name[n] for n in (*f.train, *f.nominal)]
        assert {r.track for r in seen}.isdisjoint({by_name[n].track for n in f.test})
        assert {r.track for r in seen}.isdisjoint(fresh)  # a fresh road trains nothing, in either study
        assert {r.model for r in seen} == {f.model}
        scored = {by_name[n].track for n in f.test}
        wanted = {r.name for r in extra if r.model == f.model and r.track not in scored and r.track not in fresh}
        assert wanted == {r.name for r in seen if r.name.startswith("other/")}  # every other run it may learn from
    with pytest.raises(DataError, match="leave-one-track-out"):
        folds(own, "condition", extra=extra)


def test_an_overlapping_fold_is_refused():
    runs = grid(["dave2"], ["lake", "jungle"], ("nominal", "rain"))
    leaky = Fold("dave2", "track", "lake", ["dave2-lake-rain"], ["dave2-jungle-nominal"], ["dave2-lake-rain"])
    with pytest.raises(DataError, match="fitted on"):
        check_fold(leaky, runs)
    same_track = Fold("dave2", "track", "lake", ["dave2-jungle-rain"], ["dave2-lake-nominal"], ["dave2-lake-rain"])
    with pytest.raises(DataError, match="shares a track"):
        check_fold(same_track, runs)
    other_model = grid(["epoch"], ["jungle"], ("rain",))
    foreign = Fold("dave2", "track", "lake", ["epoch-jungle-rain"], [], ["dave2-lake-rain"])
    with pytest.raises(DataError, match="another driving model"):
        check_fold(foreign, [*runs, *other_model])


def test_every_study_kind_closes_the_loop_and_the_forecaster_needs_the_run_s_track():
    from selforacle.monitors.forecaster import fold_name
    from selforacle.study.families import closes_the_loop
    from selforacle.study.forecasting import ByHeldOutTrack
    from selforacle.study.online import monitor_for_run

    assert all(closes_the_loop(k) for k in ("forecaster", "combo", "mcdropout", "lstm-trend"))
    assert fold_name("dave2", "lake") == "forecaster-dave2-without-lake"
    kind = object.__new__(ByHeldOutTrack)
    kind.kind = "forecaster"
    with pytest.raises(DataError, match="track"):
        monitor_for_run(kind, "dave2")
