"""The closed loop's look-ahead: simulator snapshots, the fallback's direct steering, the look-ahead foresight."""

from __future__ import annotations

import numpy as np
import pytest

from selforacle.alarms import Episodes
from selforacle.data.recordings import read_log
from selforacle.errors import SelfOracleError
from selforacle.sim.agent_specs import make_agent
from selforacle.sim.runner import run_simulation
from selforacle.sim.simulator import Simulator
from selforacle.sim.tracks import get_track
from selforacle.study.healing_bound import ForesightOracle, LookaheadForesight
from selforacle.study.online import reference_oracle


def test_a_restored_snapshot_continues_exactly_as_if_nothing_had_run_in_between():
    straight, other = Simulator("lake", "rain", seed=3), Simulator("lake", "rain", seed=3)
    for i in range(40):
        straight.step(0.05 * np.sin(i / 5), 0.7)
        other.step(0.05 * np.sin(i / 5), 0.7)
    saved = other.snapshot()
    for _ in range(60):  # far off the road and through ACODS's restart pause
        other.step(1.0, 1.0)
    assert other.telemetry["obes"] + other.telemetry["crashes"] > 0
    other.restore(saved)
    for _ in range(25):
        a_frames, a = straight.step(-0.1, 0.5)
        b_frames, b = other.step(-0.1, 0.5)
        assert a == b
        assert np.array_equal(a_frames["center"], b_frames["center"])


def test_a_fallback_steers_the_wheels_at_once_under_the_delay_stressor_and_the_model_queues_behind_it():
    delayed = Simulator("lake", "delay", render=False, min_intensity=1.0, max_intensity=1.0)
    nominal = Simulator("lake", "nominal", render=False)
    delay_frames = int(round(delayed.environment.steering_delay_s * delayed.fps))
    assert delay_frames >= 12
    # what the wheels get: the fallback's -0.5 at once, then the model's 0.3 once its first command is due
    wheels = [0.0] * 5 + [-0.5] * (1 + delay_frames) + [0.3] * 6
    commands = [(0.0, False)] * 5 + [(-0.5, True)] + [(0.3, False)] * (delay_frames + 6)
    for (steering, direct), applied in zip(commands, wheels, strict=True):
        delayed.advance(steering, 0.6, direct=direct)
        nominal.advance(applied, 0.6)
        assert delayed.state == nominal.state
    late = Simulator("lake", "delay", render=False, min_intensity=1.0, max_intensity=1.0)
    for _ in range(5):
        late.advance(0.0, 0.6)
    late.advance(-0.5, 0.6)  # the same command from the driving model: not yet at the wheels
    assert late.state.steering == 0.0 and delayed.state.steering != 0.0


class ZoneSwerve:
    """A scripted driving model: the expert, except that it steers hard right wherever the car is within a
    stretch of the track (so it fails there whenever it drives there); its state can be snapshot."""

    def __init__(self, start: float, length: float) -> None:
        self.expert = make_agent("expert", get_track("lake"))
        self.start, self.length = start, length

    def __call__(self, frame, telemetry):
        command = self.expert(frame, telemetry)
        return (0.7, 0.8) if self.start <= float(telemetry["s"]) <= self.start + self.length else command

    def snapshot(self):
        return self.expert.snapshot()

    def restore(self, state):
        self.expert.restore(state)


def test_the_look_ahead_foresight_holds_the_handover_where_the_model_would_fail_again_and_plain_foresight_does_not(
        tmp_path):
    kwargs = {"max_seconds": 30.0, "progress": False, "seed": 1, "images": False}
    run_simulation("lake", "nominal", 1, ZoneSwerve(120.0, 60.0), tmp_path / "open", **kwargs)
    open_log = read_log(tmp_path / "open")
    assert open_log["misbehaviour"].sum() > 0

    def misbehaviours(name: str, oracle) -> int:
        run_simulation("lake", "nominal", 1, ZoneSwerve(120.0, 60.0), tmp_path / name, healing="handover",
                       oracle=oracle, fallback="expert", **kwargs)
        log = read_log(tmp_path / name)
        m = log["misbehaviour"].to_numpy() > 0
        return int((m & ~np.r_[False, m[:-1]]).sum())

    first = open_log["misbehaviour"].to_numpy() > 0
    first[int(np.flatnonzero(np.diff(first.astype(int)) < 0)[0]) + 1:] = False  # the first failure only
    open_log["misbehaviour"] = first.astype(int)
    schedule = reference_oracle("foresight", open_log, window=30, reaction=50, healing_frames=60).schedule
    assert misbehaviours("plain", ForesightOracle(schedule, 60)) > 0  # control returns inside the stretch
    lookahead = reference_oracle("foresight", open_log, window=30, reaction=50, healing_frames=60)
    assert isinstance(lookahead, LookaheadForesight) and (lookahead.horizon, lookahead.stride) == (80, 40)
    assert misbehaviours("lookahead", lookahead) == 0
    assert lookahead.rollouts >= 2  # one that failed (held), one that let the model drive again


def test_rollouts_that_find_no_failure_leave_the_run_as_it_was(tmp_path):
    kwargs = {"max_seconds": 12.0, "progress": False, "seed": 2, "images": False}
    schedule = np.zeros(400, dtype=bool)
    schedule[20:30] = True

    def log_of(name: str, oracle):
        run_simulation("lake", "nominal", 1, ZoneSwerve(1e9, 0.0), tmp_path / name, healing="handover",
                       oracle=oracle, fallback="expert", **kwargs)
        return read_log(tmp_path / name)

    oracle = LookaheadForesight(schedule, 60, horizon=40)
    shadowed = LookaheadForesight(schedule, 60, horizon=40, stride=20)
    plain, ahead = log_of("plain", ForesightOracle(schedule, 60)), log_of("ahead", oracle)
    assert oracle.rollouts == 1
    assert plain.equals(ahead)
    assert plain.equals(log_of("shadowed", shadowed))
    assert shadowed.rollouts > 1  # one where the episode would end, then one every 20 frames of model control


def test_after_a_handover_the_shadow_rollouts_foresee_a_failure_that_the_schedule_does_not(tmp_path):
    kwargs = {"max_seconds": 30.0, "progress": False, "seed": 1, "images": False}
    run_simulation("lake", "nominal", 1, ZoneSwerve(120.0, 60.0), tmp_path / "open", **kwargs)
    assert read_log(tmp_path / "open")["misbehaviour"].sum() > 0
    schedule = np.zeros(1000, dtype=bool)
    schedule[20:30] = True  # an early handover, long before the stretch where the model fails

    def failures(name: str, oracle) -> int:
        run_simulation("lake", "nominal", 1, ZoneSwerve(120.0, 60.0), tmp_path / name, healing="handover",
                       oracle=oracle, fallback="expert", **kwargs)
        return int(read_log(tmp_path / name)["misbehaviour"].sum())

    assert failures("at-episode-end", LookaheadForesight(schedule, 60, horizon=80)) > 0
    assert failures("shadowed", LookaheadForesight(schedule, 60, horizon=80, stride=40)) == 0
    idle = LookaheadForesight(np.zeros(1000, dtype=bool), 60, horizon=80, stride=40)
    assert failures("no-episode", idle) > 0 and idle.rollouts == 0  # no shadow before the first episode


def test_the_look_ahead_needs_a_model_whose_state_can_be_restored(tmp_path):
    oracle = LookaheadForesight(np.zeros(10, dtype=bool), 5, horizon=5)
    with pytest.raises(SelfOracleError, match="snapshot"):
        run_simulation("lake", "nominal", 1, lambda frame, telemetry: (0.0, 0.5), tmp_path / "x", oracle=oracle,
                       healing="handover", fallback="expert", max_seconds=1.0, progress=False, images=False)
    with pytest.raises(ValueError, match="horizon"):
        LookaheadForesight(np.zeros(3, dtype=bool), 5, horizon=0)
    with pytest.raises(ValueError, match="stride"):
        LookaheadForesight(np.zeros(3, dtype=bool), 5, horizon=5, stride=6)


def test_an_episode_knows_when_a_calm_frame_ends_it():
    episodes = Episodes(2)
    assert not episodes.ends_on_calm
    episodes.push(True)
    flags = []
    for _ in range(3):
        flags.append(episodes.ends_on_calm)
        episodes.push(False)
    assert flags == [False, False, True] and not episodes.active


def test_a_driving_model_with_a_frame_history_steers_the_same_after_a_restored_snapshot():
    from selforacle.sdc.agent import load_agent

    agent = load_agent("chauffeur")
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (160, 320, 3), dtype=np.uint8) for _ in range(6)]
    for frame in frames[:3]:
        agent.predict(frame)
    saved = agent.snapshot()
    ahead = [agent.predict(frame) for frame in frames[3:]]
    agent.predict(frames[0])  # a rollout that goes elsewhere
    agent.restore(saved)
    assert [agent.predict(frame) for frame in frames[3:]] == ahead
