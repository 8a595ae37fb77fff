"""The one alarm rule, the alarm episodes and the healing policy, offline, online and in the simulator's loop."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.alarms import Episodes, alarms, count_alarms, episode_count, episode_mask, is_alarm
from selforacle.errors import UnknownIdError
from selforacle.healing import SLOW_MPH, HealingPolicy
from selforacle.oracle import OnlineOracle, OracleStep
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.runner import drive
from selforacle.sim.simulator import Simulator

THETA = 1.0


def test_alarm_rule_scalar_and_vector_agree_and_nan_is_no_alarm():
    scores = np.array([0.5, 1.0, 1.5, math.nan, 0.999999])
    assert alarms(scores, THETA).tolist() == [False, True, True, False, False]
    assert [is_alarm(s, THETA) for s in scores] == alarms(scores, THETA).tolist()
    assert not is_alarm(None, THETA)


@settings(max_examples=100, deadline=None)
@given(s=st.lists(st.floats(0, 5), max_size=40), t=st.lists(st.floats(0, 5), min_size=1, max_size=5))
def test_count_alarms_is_the_sum_of_the_rule(s, t):
    counts = count_alarms(np.sort(np.array(s, dtype=float)), np.array(t))
    assert counts.tolist() == [int(alarms(np.array(s, dtype=float), theta).sum()) for theta in t]


def push_all(flags, h):
    e = Episodes(h)
    return [e.push(bool(a)) for a in flags], e


def test_episode_starts_at_first_alarm_lasts_through_flicker_and_ends_after_exactly_h_calm_frames():
    h = 4
    #        0  1  2  3  4  5  6  7  8  9 10 11 12
    flags = [0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 0, 1, 0]
    inside, e = push_all(flags, h)
    # alarm at 2, flicker at 3, alarm at 4, then calm 5..8 (h = 4 frames) still healing, 9 is free
    assert inside == [False, False, True, True, True, True, True, True, True, False, False, True, True]
    assert e.count == 2
    assert episode_mask(np.array(flags), h).tolist() == inside
    assert episode_count(np.array(flags), h) == 2


def test_zero_healing_frames_covers_the_alarm_frames_only():
    inside, _ = push_all([1, 0, 1, 1, 0], 0)
    assert inside == [True, False, True, True, False]


def test_reset_ends_the_episode():
    e = Episodes(10)
    assert e.push(True) and e.push(False)
    e.reset()
    assert not e.active and not e.push(False)
    assert e.push(True) and e.started and e.count == 2


@settings(max_examples=200, deadline=None)
@given(flags=st.lists(st.booleans(), max_size=60), h=st.integers(0, 8))
def test_streaming_episodes_equal_the_vectorised_mask(flags, h):
    inside, e = push_all(flags, h)
    assert inside == episode_mask(np.array(flags, dtype=bool), h).tolist()
    assert e.count == episode_count(np.array(flags, dtype=bool), h)


def test_bad_healing_frames_and_action_are_rejected():
    with pytest.raises(ValueError):
        Episodes(-1)
    with pytest.raises(UnknownIdError):
        HealingPolicy("swerve")


def test_policy_acts_only_in_an_episode():
    healing = OracleStep(loss=2.0, score=2.0, state="normal", threshold=THETA, healing=True)
    calm = OracleStep(loss=0.1, score=0.1, state="normal", threshold=THETA, healing=False)
    slow, stop, none = HealingPolicy("slow"), HealingPolicy("stop"), HealingPolicy("none")
    assert slow.control(1.0, SLOW_MPH + 5, healing) == (0.0, pytest.approx(0.5))
    assert slow.control(1.0, SLOW_MPH - 1, healing) == (1.0, 0.0)  # below the cap the model drives
    assert slow.control(1.0, 25.0, healing, speed_limit=30.0) == (0.0, 1.0)
    assert slow.control(1.0, 25.0, calm, speed_limit=30.0) == (1.0, 0.0)
    assert stop.control(1.0, 3.0, healing) == (0.0, 1.0)
    assert stop.control(1.0, 3.0, calm) == (1.0, 0.0)
    assert none.control(1.0, 25.0, healing) == (1.0, 0.0)
    assert none.control(-0.3, 25.0, None) == (0.0, pytest.approx(0.3))


class ScriptedMonitor:
    """A monitor stand-in: theta(eps) = THETA, k = 1, and its stream returns `values[i]` at the i-th frame."""

    filter_k_ = 1
    reads_telemetry = False

    def __init__(self, values):
        self.values = list(values)
        self.calls = 0

    def threshold(self, eps):
        return THETA if eps <= 0.05 else 0.8 * THETA

    def stream(self):
        monitor = self

        class Stream:
            def push(self, frame):
                v = monitor.values[min(monitor.calls, len(monitor.values) - 1)]
                monitor.calls += 1
                return v

        return Stream()


def test_oracle_reports_episode_state_and_calls_on_alarm_once():
    values = [0.1, 2.0, 0.5, 2.0] + [0.1] * 4
    calls = []
    oracle = OnlineOracle(ScriptedMonitor(values), epsilon=0.05, healing_frames=3, on_alarm=calls.append)
    steps = [oracle.step(None) for _ in values]
    assert [s.healing for s in steps] == [False, True, True, True, True, True, True, False]
    assert [s.episode_start for s in steps] == [False, True] + [False] * 6
    assert len(calls) == 1 and oracle.episodes == 1 and not oracle.in_episode


class Capture:
    """Recorder stand-in keeping (speed, healing, brake, misbehaviour) per frame."""

    def __init__(self):
        self.rows = []

    def write(self, frames, tel, steering, throttle, brake, step):
        self.rows.append((float(tel["speed"]), bool(step.healing), float(brake), bool(tel["misbehaviour"]),
                          bool(tel["restarted"])))


def drive_scripted(values, healing, seconds, h, agent="expert"):
    sim = Simulator("lake", "nominal", render=False, fps=12.0)
    oracle = OnlineOracle(ScriptedMonitor(values), epsilon=0.05, healing_frames=h)
    pilot = make_agent(agent, sim.track, speed_limit=30.0, fps=12.0)
    rec = Capture()
    counts = drive(sim, pilot, 5, recorder=rec, oracle=oracle, healing=healing, speed_limit=30.0,
                   max_seconds=seconds)
    return rec.rows, counts, oracle


def test_simulator_under_slow_healing_is_slower_during_the_episode_and_back_to_the_limit_after():
    # calm for 20 s (cruise at 30 mph), alarms for 2 s, then calm: the episode lasts 2 s + h = 8 s of calm frames
    fps, h = 12, 96
    values = [0.2] * (20 * fps) + [2.0] * (2 * fps) + [0.2] * (30 * fps)
    rows, counts, _ = drive_scripted(values, "slow", 50.0, h)
    speed = np.array([r[0] for r in rows])
    healing = np.array([r[1] for r in rows])
    start, end = 20 * fps, 22 * fps + h  # first episode frame, first free frame
    assert not healing[:start].any() and healing[start:end].all() and not healing[end:].any()
    assert counts["healing_frames"] == end - start and counts["episodes"] == 1
    assert speed[start - 1] > 25  # cruising before the alarm
    late = speed[start + 4 * fps:end]  # the last part of the episode, after braking down
    assert late.max() <= SLOW_MPH + 0.5 and late.min() > 0.5 * SLOW_MPH  # capped, not stopped
    assert speed[end + 10 * fps:].min() > 25  # the model's limit again once the episode is over
    # the calm frames after the alarms are healed too (the old flag released at the first calm frame)
    assert speed[22 * fps + 6 * fps] <= SLOW_MPH + 0.5


def test_simulator_under_stop_healing_halts_and_drives_again_after_the_episode():
    fps, h = 12, 48
    values = [0.2] * (15 * fps) + [2.0] * fps + [0.2] * (30 * fps)
    rows, _, _ = drive_scripted(values, "stop", 40.0, h)
    speed = np.array([r[0] for r in rows])
    end = 16 * fps + h
    assert speed[end - 1] < 0.5  # halted by the end of the episode
    assert all(r[2] == 1.0 for r in rows[15 * fps:end])
    assert speed[end + 12 * fps:].min() > 20  # handed back


def test_a_restart_ends_the_episode():
    # alarms on the first frames, an episode that would outlast the run; steering hard left leaves the road
    values = [2.0] * 3 + [0.2] * 10_000
    rows, counts, oracle = drive_scripted(values, "slow", 30.0, 10_000, agent="constant:1.0")
    restarts = [i for i, r in enumerate(rows) if r[4]]
    assert restarts, "the car never left the road"
    first = restarts[0]
    # `restarted` marks the first observation after the restart: healing up to it, none from it on
    assert all(r[1] for r in rows[:first])
    assert not any(r[1] for r in rows[first:])  # the restart ended it, and no alarm came since
    assert counts["episodes"] == 1 and not oracle.in_episode
