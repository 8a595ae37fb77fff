"""The Agent and Oracle protocols, the one control step, the remote agent and user driving networks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from torch import nn

from selforacle.bridge.client import RemoteAgent, connect_dict
from selforacle.bridge.protocol import FRAME_SHAPE, decode_telemetry, encode_telemetry
from selforacle.bridge.server import Bridge
from selforacle.control import Agent, Control, Controller, Oracle, reset
from selforacle.oracle import OnlineOracle, OracleStep
from selforacle.sdc.agent import ModelAgent, module_agent
from selforacle.sim.agent_specs import ConstantAgent, make_agent
from selforacle.sim.runner import RunSummary, drive
from selforacle.sim.simulator import Simulator
from selforacle.sim.tracks import get_track

FRAME = np.full(FRAME_SHAPE, 90, dtype=np.uint8)


class Scripted:
    """An oracle stand-in (the `Oracle` protocol): scores follow a script, theta 1."""

    def __init__(self, scores, healing=None):
        self.scores, self.healing, self.i, self.resets = list(scores), healing, 0, 0

    def step(self, frame):
        s = self.scores[min(self.i, len(self.scores) - 1)]
        heal = bool(self.healing[min(self.i, len(self.healing) - 1)]) if self.healing else s >= 1.0
        self.i += 1
        return OracleStep(loss=s, score=s, state="alarm" if s >= 1.0 else "normal", threshold=1.0, healing=heal)

    def reset(self):
        self.resets += 1


class Steady:
    def __init__(self, steering=0.0, throttle=1.0):
        self.steering, self.throttle, self.resets = steering, throttle, 0

    def __call__(self, frame, telemetry):
        return self.steering, self.throttle

    def reset(self):
        self.resets += 1


class MonitorStub:
    filter_k_ = 1
    reads_telemetry = False

    def threshold(self, eps):
        return 1.0

    def stream(self):
        class Stream:
            def push(self, frame):
                return 0.5

        return Stream()


def test_protocols_are_runtime_checkable():
    assert isinstance(Steady(), Agent) and isinstance(lambda frame, telemetry: (0.0, 0.0), Agent)
    assert isinstance(ConstantAgent(0.1), Agent) and not isinstance(3, Agent)
    assert isinstance(OnlineOracle(MonitorStub()), Oracle) and isinstance(Scripted([0.1]), Oracle)
    assert not isinstance(Steady(), Oracle)  # no step()


def test_an_online_monitor_declares_what_it_reads():
    """The oracle asks the monitor's declaration, never probes it: one without `reads_telemetry` is refused."""
    from selforacle.control import Attaching, ReadsTelemetry
    from selforacle.errors import DataError

    oracle = OnlineOracle(MonitorStub())
    assert isinstance(oracle, ReadsTelemetry) and oracle.needs_telemetry is False
    assert not isinstance(Scripted([0.1]), ReadsTelemetry) and not isinstance(oracle, Attaching)
    undeclared = type("Undeclared", (), {"filter_k_": 1, "threshold": lambda self, e: 1.0,
                                         "stream": MonitorStub.stream})
    with pytest.raises(DataError, match="reads_telemetry"):
        OnlineOracle(undeclared())


def test_reset_calls_only_what_can_reset():
    agent, oracle = Steady(), Scripted([0.1])
    reset(agent, None, oracle, lambda f, t: (0, 0))
    assert agent.resets == oracle.resets == 1
    Controller(agent, oracle).reset()
    assert agent.resets == oracle.resets == 2


@settings(max_examples=200, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 40), st.sampled_from(["none", "slow", "stop"]),
       st.floats(0, 2), st.sampled_from([None, 30.0]))
def test_control_step_is_always_a_valid_command(steering, throttle, speed, healing, score, limit):
    c = Controller(Steady(steering, throttle), Scripted([score]), healing=healing, speed_limit=limit)
    control = c.step(FRAME, {"speed": speed})
    assert -1 <= control.steering <= 1 and control.throttle >= 0 and 0 <= control.brake <= 1
    assert control.healing == (healing != "none" and score >= 1.0)
    assert control.confidence == (-1 if score >= 1.0 else 1) and control.loss == score
    if healing == "stop" and score >= 1.0:
        assert (control.throttle, control.brake) == (0.0, 1.0)


def test_control_step_refuses_a_non_finite_command_and_healing_without_an_oracle():
    with pytest.raises(ValueError, match="steering=nan"):
        Controller(Steady(math.nan, 0.5)).step(FRAME, {"speed": 3.0})
    with pytest.raises(ValueError, match="needs an oracle"):
        Controller(Steady(), healing="slow")
    assert Control(0.0, 0.5, 0.0).confidence == 1 and Control(0.0, 0.5, 0.0).loss == 0.0


def test_the_bridge_replies_what_the_control_step_decides():
    scores, speed = [0.2, 1.5, 0.3, 0.2], 18.0
    packet = encode_telemetry(FRAME, 0.0, 0.5, speed)
    bridge = Bridge(Steady(0.3, 0.9), Scripted(scores), healing="slow")
    replies = [bridge.on_telemetry(packet)[1] for _ in scores]
    reference = Controller(Steady(0.3, 0.9), Scripted(scores), healing="slow")
    image = decode_telemetry(packet).image
    for reply in replies:
        control = reference.step(image, {"speed": speed})
        assert float(reply["steering_angle"]) == pytest.approx(control.steering)
        assert float(reply["brake"]) == pytest.approx(control.brake)
        assert float(reply["throttle"]) == pytest.approx(-control.brake if control.brake else control.throttle)
        assert int(reply["confidence"]) == control.confidence


class TinyNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.seen = []
        self.linear = nn.Linear(3, 1)

    def forward(self, x):
        self.seen.append(tuple(x.shape))
        return torch.tanh(self.linear(x.mean(dim=(2, 3))))  # (N, 1)


def test_a_torch_module_becomes_an_agent_with_the_preprocessing_and_the_throttle_rule():
    net = TinyNet()
    agent = make_agent(net, get_track("lake"))
    assert isinstance(agent, ModelAgent) and isinstance(agent, Agent) and agent.name == "module:TinyNet"
    steering, throttle = agent(FRAME, {"speed": 10.0})
    assert net.seen == [(1, 3, 66, 200)] and -1 <= steering <= 1
    assert throttle == pytest.approx(1 - steering**2 - (10 / 30) ** 2)
    assert not net.training  # put in eval mode
    with pytest.raises(TypeError):
        module_agent(lambda x: x)
    plain = Steady()
    assert make_agent(plain, get_track("lake")) is plain


class StubClient:
    """What RemoteAgent needs of a UdacityClient, answering from a script."""

    def __init__(self, replies):
        self.replies, self.sent, self.rtt_seconds = list(replies), [], []

    def request(self, payload, timeout):
        self.sent.append(payload)
        self.rtt_seconds.append(0.001)
        return self.replies[min(len(self.sent) - 1, len(self.replies) - 1)]

    def close(self):
        pass


def test_remote_agent_drives_the_simulators_runner_with_the_servers_commands():
    steer = {"steering_angle": "0.100000", "throttle": "0.800000", "brake": "0.000000", "confidence": "1"}
    braking = {"steering_angle": "-0.200000", "throttle": "-0.400000", "brake": "0.400000", "confidence": "-1"}
    agent = RemoteAgent("http://127.0.0.1:9")
    agent.client = StubClient([("steer", steer), ("manual", {}), ("steer", braking)])
    assert isinstance(agent, Agent)
    sim = Simulator("lake", "nominal", fps=12.0, cameras=("center",))
    try:
        tel = sim.telemetry
        assert agent(sim.observe()["center"], tel) == (0.1, 0.8)
        assert agent(sim.observe()["center"], tel) == (0.0, 0.0)  # manual: nothing to apply
        assert agent(sim.observe()["center"], tel) == (-0.2, -0.4)  # braking: a negative throttle
        counts = drive(sim, agent, 1, speed_limit=None, max_seconds=1.0)
    finally:
        sim.close()
    assert counts["frames"] == 12 and len(agent.client.sent) == 15
    assert agent.manual_replies == 1 and agent.alarm_frames == 13
    sent = decode_telemetry(agent.client.sent[-1])
    assert sent.extra["track"] == "lake" and sent.image.shape == FRAME_SHAPE
    with pytest.raises(Exception, match="rendered frames"):
        agent(None, tel)


def test_connect_json_keeps_the_old_keys():
    s = RunSummary("lake", "nominal", "normal", 96, 0, 0, 0, 0, 7, 8.0, 9.0, None,
                   {"manual_replies": 2, "rtt_ms": {"median": 3.0}})
    d = connect_dict(s)
    assert d["alarm_frames"] == d["alarms"] == 7 and d["manual_replies"] == 2 and d["rtt_ms"] == {"median": 3.0}
    assert {"frames", "laps", "obes", "crashes", "sim_seconds", "wall_seconds", "misbehaviour_frames", "fps"} <= set(d)
