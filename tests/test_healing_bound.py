"""The perfect-monitor bound of the closed loop (selforacle.study.healing_bound): its alarm schedule and oracle."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from selforacle.alarms import episode_mask
from selforacle.study.healing_bound import ForesightOracle, foresight_alarms


def test_alarms_are_the_anomalous_window_of_each_episode():
    m = np.zeros(200, dtype=bool)
    m[120:130] = True  # one episode starting at 120
    m[10:12] = True  # too early for a full window: clipped at 0
    alarm = foresight_alarms(m, window=30, reaction=50)
    assert np.flatnonzero(alarm).tolist() == list(range(40, 70))


@given(st.lists(st.booleans(), min_size=1, max_size=300), st.integers(0, 80))
def test_oracle_episodes_follow_the_alarm_rule(schedule, healing):
    schedule = np.array(schedule)
    oracle = ForesightOracle(schedule, healing)
    steps = [oracle.step(np.zeros((2, 2, 3), np.uint8)) for _ in schedule]
    assert [s.alarm for s in steps] == schedule.tolist()
    assert [s.healing for s in steps] == episode_mask(schedule, healing).tolist()


def test_reset_ends_the_episode_but_keeps_the_frame_count():
    oracle = ForesightOracle(np.array([True, False, False, True]), healing_frames=10)
    frame = np.zeros((2, 2, 3), np.uint8)
    assert oracle.step(frame).healing
    oracle.reset()
    assert not oracle.step(frame).healing
    assert not oracle.step(frame).healing
    assert oracle.step(frame).episode_start


def test_through_alarms_until_the_misbehaviour_starts():
    m = np.zeros(200, dtype=bool)
    m[120:130] = True
    assert np.flatnonzero(foresight_alarms(m, window=30, reaction=50, through=True)).tolist() == list(range(40, 120))
