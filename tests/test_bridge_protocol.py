"""Bridge without sockets: telemetry validation, steer encoding, the Bridge's replies, healing and recording."""

from __future__ import annotations

import base64
import io
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from selforacle.bridge.protocol import (
    FRAME_SHAPE,
    Command,
    PacketError,
    decode_telemetry,
    encode_image,
    encode_steer,
    encode_telemetry,
)
from selforacle.bridge.recorder import BridgeRecorder, MisbehaviourTracker
from selforacle.bridge.server import Bridge
from selforacle.data.recordings import read_recording
from selforacle.healing import SLOW_MPH
from selforacle.oracle import OracleStep

FRAME = np.full(FRAME_SHAPE, 90, dtype=np.uint8)
FRAME[100:, 140:180] = 200
GOOD = encode_telemetry(FRAME, 0.1, 0.5, 12.0, lapNumber=2, crash=0, tot_obes=0, tot_crashes=0)
SAFE = {"steering_angle": "0.000000", "throttle": "0.000000"}


class FakeAgent:
    """Steers 0.25 and remembers what it saw."""

    def __init__(self, steering: float = 0.25, throttle: float = 0.8) -> None:
        self.steering, self.throttle, self.seen, self.resets = steering, throttle, [], 0

    def __call__(self, frame, telemetry):
        self.seen.append((frame.shape, frame.dtype, telemetry["speed"]))
        return self.steering, self.throttle

    def reset(self):
        self.resets += 1


class ScriptedOracle:
    """An oracle whose states follow a script (score, alarm)."""

    def __init__(self, scores: list[float], theta: float = 1.0) -> None:
        self.scores, self.theta, self.i = scores, theta, 0

    def step(self, frame):
        s = self.scores[min(self.i, len(self.scores) - 1)]
        self.i += 1
        state = "alarm" if s >= self.theta else ("warning" if s >= 0.5 * self.theta else "normal")
        return OracleStep(loss=s, score=s, state=state, threshold=self.theta)

    def reset(self):
        self.i = 0


def jpeg_b64(image: np.ndarray, fmt: str = "JPEG") -> str:
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, format=fmt)
    return base64.b64encode(buffer.getvalue()).decode()


def test_decode_round_trip_keeps_size_and_fields() -> None:
    t = decode_telemetry(GOOD)
    assert t.image.shape == FRAME_SHAPE and t.image.dtype == np.uint8
    assert np.abs(t.image.astype(int) - FRAME).mean() < 3  # JPEG, close to the original
    assert (t.steering, t.throttle, t.speed) == pytest.approx((0.1, 0.5, 12.0))
    assert t.extra == {"lap": 2.0, "crash": 0.0, "tot_obes": 0.0, "tot_crashes": 0.0}


def test_decode_accepts_comma_decimals_from_localised_simulators() -> None:
    assert decode_telemetry({**GOOD, "speed": "12,5"}).speed == 12.5


def huge_jpeg_header() -> str:
    """A small JPEG whose frame header claims 60000x60000 pixels (a decompression bomb)."""
    raw = bytearray(base64.b64decode(jpeg_b64(np.zeros((8, 8, 3), np.uint8))))
    sof = raw.index(b"\xff\xc0")
    raw[sof + 5:sof + 9] = (60000).to_bytes(2, "big") * 2
    return base64.b64encode(bytes(raw)).decode()


MALFORMED = {
    "not base64": {**GOOD, "image": "not base64 at all!!"},
    "png": {**GOOD, "image": jpeg_b64(FRAME, "PNG")},
    "truncated jpeg": {**GOOD, "image": base64.b64encode(base64.b64decode(GOOD["image"])[:200]).decode()},
    "wrong size": {**GOOD, "image": jpeg_b64(np.zeros((80, 160, 3), np.uint8))},
    "missing speed": {k: v for k, v in GOOD.items() if k != "speed"},
    "text speed": {**GOOD, "speed": "fast"},
    "nan steering": {**GOOD, "steering_angle": "NaN"},
    "inf throttle": {**GOOD, "throttle": "inf"},
    "nan counter": {**GOOD, "tot_obes": "nan"},
    "list image": {**GOOD, "image": [1, 2]},
    "bool speed": {**GOOD, "speed": True},
    "not an object": "telemetry",
    "huge integer": {**GOOD, "speed": 10**400},
    "declares 60000x60000": {**GOOD, "image": huge_jpeg_header()},
}


@pytest.mark.parametrize("name", list(MALFORMED))
def test_malformed_packets_raise_packet_error(name: str) -> None:
    with pytest.raises(PacketError):
        decode_telemetry(MALFORMED[name])


@pytest.mark.parametrize("name", list(MALFORMED))
def test_bridge_answers_malformed_with_safe_steer_and_serves_the_next(name: str) -> None:
    agent = FakeAgent()
    bridge = Bridge(agent)
    event, payload = bridge.on_telemetry(MALFORMED[name])
    assert event == "steer" and {k: payload[k] for k in SAFE} == SAFE
    assert bridge.stats.malformed == 1 and agent.seen == []
    event, payload = bridge.on_telemetry(GOOD)
    assert event == "steer" and float(payload["steering_angle"]) == 0.25
    assert agent.seen == [(FRAME_SHAPE, np.uint8, 12.0)] and bridge.stats.frames == 1


def test_manual_and_connect() -> None:
    agent = FakeAgent()
    bridge = Bridge(agent)
    assert bridge.on_telemetry({}) == ("manual", {})
    assert bridge.on_telemetry(None) == ("manual", {})
    first = bridge.on_connect()
    assert {k: first[k] for k in SAFE} == SAFE and agent.resets == 1 and bridge.stats.manual == 2


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.dictionaries(st.sampled_from(["steering_angle", "throttle", "speed", "image", "brake", "lapNumber",
                                        "crash", "tot_obes", "track"]),
                       st.one_of(st.text(max_size=20), st.floats(allow_nan=True), st.integers(), st.none(),
                                 st.binary(max_size=20), st.lists(st.integers(), max_size=3)), max_size=9))
def test_any_packet_gets_a_finite_answer(packet: dict) -> None:
    event, payload = Bridge(FakeAgent()).on_telemetry(packet)
    assert event in ("steer", "manual")
    for value in payload.values():
        assert math.isfinite(float(value))


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([-1, 0, 1, 7]))
def test_steer_is_always_finite_strings_in_range(s: float, t: float, loss: float, conf: int) -> None:
    payload = encode_steer(Command(s, t, abs(t) if math.isfinite(t) else t, conf, loss))
    assert all(isinstance(v, str) for v in payload.values())
    values = {k: float(v) for k, v in payload.items()}
    assert all(math.isfinite(v) for v in values.values())
    assert -1 <= values["steering_angle"] <= 1 and -1 <= values["throttle"] <= 1 and 0 <= values["brake"] <= 1
    assert values["confidence"] in (-1, 0, 1)


def test_agent_returning_nan_gets_the_safe_answer() -> None:
    bridge = Bridge(FakeAgent(steering=math.nan))
    event, payload = bridge.on_telemetry(GOOD)
    assert {k: payload[k] for k in SAFE} == SAFE and bridge.stats.errors == 1


def test_confidence_and_loss_follow_the_oracle() -> None:
    bridge = Bridge(FakeAgent(), ScriptedOracle([0.1, 0.6, 1.5]))
    confidences, losses = [], []
    for _ in range(3):
        _, payload = bridge.on_telemetry(GOOD)
        confidences.append(payload["confidence"])
        losses.append(float(payload["loss"]))
    assert confidences == ["1", "0", "-1"] and losses == pytest.approx([0.1, 0.6, 1.5])


class ScriptedMonitor:
    """A monitor stand-in for a real OnlineOracle: theta 1.0, k 1, its stream returns the scripted scores."""

    filter_k_ = 1
    reads_telemetry = False

    def __init__(self, scores: list[float]) -> None:
        self.scores = iter(scores)  # one script over the monitor's life, across new streams

    def threshold(self, eps: float) -> float:
        return 1.0 if eps <= 0.05 else 0.5

    def stream(self):
        scores = self.scores

        class Stream:
            def push(self, frame):
                return next(scores)

        return Stream()


@pytest.mark.parametrize("healing", ["slow", "stop"])
def test_healing_lasts_for_the_oracles_episode(healing: str) -> None:
    from selforacle.oracle import OnlineOracle

    scores = [0.2, 1.5, 0.9, 1.2, 0.2, 0.2, 0.2, 0.2]  # alarms at 1 and 3 (flicker at 2), calm 4, 5 heal (h=2)
    oracle = OnlineOracle(ScriptedMonitor(scores), epsilon=0.05, healing_frames=2)
    bridge = Bridge(FakeAgent(steering=0.0, throttle=1.0), oracle, healing=healing)
    packet = {**GOOD, "speed": f"{SLOW_MPH + 5:.1f}"}
    payloads = [bridge.on_telemetry(packet)[1] for _ in scores]
    throttles = [float(p["throttle"]) for p in payloads]
    brakes = [float(p["brake"]) for p in payloads]
    want = -1.0 if healing == "stop" else -0.5  # 5 mph above SLOW_MPH: brake 0.5
    assert throttles == [1.0] + [want] * 5 + [1.0, 1.0]
    assert brakes == [0.0] + [-want] * 5 + [0.0, 0.0]  # brake and negative throttle say the same
    assert [p["confidence"] for p in payloads] == ["1"] + ["-1"] * 5 + ["1", "1"]  # -1 while healing acts
    assert bridge.stats.alarms == 2


def test_reconnect_ends_the_episode() -> None:
    from selforacle.oracle import OnlineOracle

    oracle = OnlineOracle(ScriptedMonitor([1.5, 0.2, 0.2]), epsilon=0.05, healing_frames=10)
    bridge = Bridge(FakeAgent(steering=0.0, throttle=1.0), oracle, healing="stop")
    assert float(bridge.on_telemetry(GOOD)[1]["throttle"]) == -1.0
    assert float(bridge.on_telemetry(GOOD)[1]["throttle"]) == -1.0  # calm, still in the episode
    bridge.on_connect()
    assert float(bridge.on_telemetry(GOOD)[1]["throttle"]) == 1.0


def test_misbehaviour_tracker_counters_and_crash_flag() -> None:
    tracker = MisbehaviourTracker()
    seq = [{"tot_obes": 0, "tot_crashes": 0}, {"tot_obes": 1, "tot_crashes": 0}, {"tot_obes": 1, "tot_crashes": 0},
           {"tot_obes": 1, "tot_crashes": 0, "crash": 1}, {"tot_obes": 1, "tot_crashes": 1}, {}]
    assert [tracker.update(e) for e in seq] == [(0, 0), (0, 1), (0, 0), (1, 0), (1, 0), (0, 0)]


def test_recording_has_the_simulator_fields(tmp_path) -> None:
    with BridgeRecorder(tmp_path / "rec", monitor=True) as rec:
        bridge = Bridge(FakeAgent(), ScriptedOracle([0.1, 0.2, 0.3]), recorder=rec)
        for obes in (0, 1, 1):
            bridge.on_telemetry({**GOOD, "tot_obes": str(obes)})
        bridge.on_telemetry(MALFORMED["png"])  # not recorded
    log = read_recording(tmp_path / "rec").log
    assert list(log["frame"]) == [0, 1, 2] and list(log["misbehaviour"]) == [0, 1, 0]
    assert list(log["lap"]) == [2, 2, 2] and list(log["loss"]) == pytest.approx([0.1, 0.2, 0.3])
    assert all(p is not None and p.is_file() for p in log["center_path"])


def test_image_encoding_matches_what_the_decoder_expects() -> None:
    assert decode_telemetry({**GOOD, "image": encode_image(FRAME, quality=50)}).image.shape == FRAME_SHAPE


def test_deferred_recording_keeps_every_row_in_order(tmp_path) -> None:
    with BridgeRecorder(tmp_path / "rec") as rec:
        bridge = Bridge(FakeAgent(), recorder=rec, defer_record=True)
        bridge.on_telemetry({**GOOD, "tot_obes": "0"})
        assert bridge.has_pending_record and rec.count == 0  # not written before the reply
        bridge.on_telemetry({**GOOD, "tot_obes": "1"})  # the pending row is written first
        assert rec.count == 1
        bridge.flush_record()
        assert not bridge.has_pending_record and rec.count == 2
    log = read_recording(tmp_path / "rec").log
    assert list(log["frame"]) == [0, 1] and list(log["obe"]) == [0, 1]


def test_client_parses_foreign_steer_payloads_safely() -> None:
    from selforacle.bridge.client import parse_steer

    assert parse_steer({"steering_angle": "0.5", "throttle": "0.2", "brake": "0"}) == (0.5, 0.2, 0.0)
    assert parse_steer({"steering_angle": "nan", "throttle": "inf", "brake": "x"}) == (0.0, 0.0, 0.0)
    assert parse_steer(["not", "a", "dict"]) == parse_steer(None) == (0.0, 0.0, 0.0)
