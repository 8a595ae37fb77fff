"""The drive server over real sockets: a python-socketio 4.x client that behaves like the Udacity simulator.

The server runs in a child process (`selforacle.bridge.process.ServerProcess`, `python -m selforacle.bridge`),
so eventlet never enters the test process; it binds 127.0.0.1 on a free port (port 0).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

pytest.importorskip("socketio")
pytest.importorskip("eventlet")

from selforacle.bridge.client import UdacityClient  # noqa: E402
from selforacle.bridge.process import ServerProcess  # noqa: E402
from selforacle.bridge.protocol import FRAME_SHAPE, encode_telemetry  # noqa: E402
from selforacle.cli import main  # noqa: E402
from selforacle.data.recordings import read_recording  # noqa: E402
from selforacle.sim.synthetic import road_frames, write_recording  # noqa: E402

ZEROS = {"steering_angle": "0.000000", "throttle": "0.000000"}


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A DAVE-2 file (1 epoch on 40 synthetic frames) and an SAE file (1 epoch): tiny but real."""
    import torch

    from selforacle.monitors import make
    from selforacle.sdc.training import TrainingConfig, train_and_save

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("bridge-models")
    write_recording(root / "train", road_frames(40, seed=1))
    train_and_save("dave2", [root / "train"], root / "dave2.pt",
                   TrainingConfig(epochs=1, batch_size=16, progress=False, threads=1, side_cameras=False))
    sae = make("sae", epochs=1)
    sae.fit(np.stack([sae.preprocess(f) for f in road_frames(60, seed=2)]))
    sae.save(root / "sae.pt")
    return root / "dave2.pt", root / "sae.pt"


@pytest.fixture(scope="module")
def server(models, tmp_path_factory):
    record = tmp_path_factory.mktemp("bridge-rec") / "served"
    with ServerProcess(["--agent", str(models[0]), "--monitor", str(models[1]), "--record", str(record),
                        "--quiet"]) as srv:
        srv.record = record
        yield srv


def packet(frame: np.ndarray, speed: float = 8.0, **fields) -> dict:
    return encode_telemetry(frame, 0.0, 0.2, speed, lapNumber=1, crash=0, tot_obes=0, tot_crashes=0, **fields)


def test_server_binds_loopback_on_a_free_port(server) -> None:
    assert server.url.startswith("http://127.0.0.1:") and server.returncode is None


def test_telemetry_and_steer_exchange(server) -> None:
    frames = road_frames(6, seed=5)
    with UdacityClient(server.url) as client:
        first = client.connect()
        assert {k: first[k] for k in ZEROS} == ZEROS  # one steer with zeros on connect
        for frame in frames:
            event, data = client.request(packet(frame))
            assert event == "steer"
            assert all(isinstance(v, str) for v in data.values())
            assert set(data) >= {"steering_angle", "throttle", "brake", "confidence", "loss"}
            assert -1 <= float(data["steering_angle"]) <= 1 and data["confidence"] in ("-1", "0", "1")
            assert math.isfinite(float(data["loss"])) and float(data["loss"]) > 0  # the SAE scored the frame
        assert len(client.rtt_seconds) == len(frames)
        stats = client.server_stats()
    assert stats["frames"] >= len(frames) and stats["server_ms_mean"] > 0


def test_empty_telemetry_gets_manual(server) -> None:
    with UdacityClient(server.url) as client:
        client.connect()
        assert client.request({}) == ("manual", {})
        assert client.request(None) == ("manual", {})


def test_malformed_packets_get_safe_answers_and_the_next_good_packet_is_served(server) -> None:
    frame = road_frames(1, seed=6)[0]
    good = packet(frame)
    bad = [{**good, "image": "%%%not-base64"}, {**good, "image": encode_telemetry(frame[:80, :160], 0, 0, 0)["image"]},
           {**good, "speed": "NaN"}, {**good, "throttle": "1e999"}, {"image": good["image"]},
           {**good, "steering_angle": "left"}, "a string", [1, 2, 3], (good, good)]  # a tuple: two arguments
    with UdacityClient(server.url) as client:
        client.connect()
        before = client.server_stats()["malformed"]
        for _ in range(25):  # 225 malformed packets in a row
            for p in bad:
                event, data = client.request(p)
                assert event == "steer" and {k: data[k] for k in ZEROS} == ZEROS
                assert all(math.isfinite(float(v)) for v in data.values())
        event, data = client.request(good)
        assert event == "steer" and float(data["throttle"]) != 0.0
        stats = client.server_stats()
    assert stats["malformed"] - before == 25 * len(bad) and server.returncode is None


def test_recorded_frames_have_the_simulator_size(server) -> None:
    with UdacityClient(server.url) as client:
        client.connect()
        client.request(packet(road_frames(1, seed=7)[0]))
    rec = read_recording(server.record)
    with Image.open(rec.log["center_path"].iloc[-1]) as img:
        assert (img.height, img.width) == FRAME_SHAPE[:2]


def test_embedded_simulator_drives_through_the_server_and_the_recording_evaluates(models, tmp_path) -> None:
    record = tmp_path / "drive-run"
    with ServerProcess(["--agent", str(models[0]), "--monitor", str(models[1]), "--record", str(record),
                        "--healing", "slow", "--quiet"]) as srv:
        res = CliRunner().invoke(main, ["sim", "connect", "--url", srv.url, "--track", "lake",
                                        "--max-seconds", "8", "--json"])
        assert res.exit_code == 0, res.output
        summary = json.loads(res.output)
    assert srv.returncode == 0 and "served 96 frames" in "".join(srv.stdout)
    assert summary["frames"] == 96 and summary["rtt_ms"]["median"] > 0
    assert summary["manual_replies"] == 0 and summary["alarm_frames"] == summary["alarms"]  # the old keys
    assert summary["extra"]["agent"] == f"RemoteAgent({srv.url!r})"  # the simulator's runner drove it
    log = read_recording(record).log
    assert len(log) == 96 and list(log["frame"]) == list(range(96))
    assert set(log["track"]) == {"lake"} and log["speed"].max() > 1.0  # the car moved on the server's commands
    assert int(log["misbehaviour"].sum()) == int((log["tot_obes"].diff() > 0).sum() + log["crashed"].sum())
    runner = CliRunner()
    scores = tmp_path / "SCORES.csv"
    res = runner.invoke(main, ["monitor", "score", "--monitor", str(models[1]), "--data", str(record),
                               "--out", str(scores)])
    assert res.exit_code == 0, res.output
    for source in (scores, record / "driving_log.csv"):  # rescored, and the live loss column as recorded
        out = tmp_path / f"{source.stem}.json"
        res = runner.invoke(main, ["evaluate", str(source), "--epsilon", "0.05", "--monitor", str(models[1]),
                                   "--window", "10", "--reaction", "10", "--healing", "10", "--out", str(out)])
        assert res.exit_code == 0, res.output
        metrics = json.loads(out.read_text())
        assert metrics["normal_windows"] + metrics["anomalous_windows"] > 0


def test_default_dave2_weights_serve_when_they_exist() -> None:
    from selforacle.sdc.weights import default_weights_path

    if not default_weights_path("dave2").is_file():
        pytest.skip("no default DAVE-2 weights (benchmarks/train_default_models.py writes them)")
    with ServerProcess(["--agent", "dave2", "--quiet"]) as srv, UdacityClient(srv.url) as client:
        client.connect()
        event, data = client.request(packet(road_frames(1, seed=8)[0]))
    assert event == "steer" and data["confidence"] == "1" and -1 <= float(data["steering_angle"]) <= 1


def test_port_in_use_and_existing_recording_are_refused(server, models, tmp_path) -> None:
    from selforacle.bridge.client import BridgeError

    port = server.url.rsplit(":", 1)[1]
    with pytest.raises(BridgeError, match="cannot listen on 127.0.0.1:"):
        ServerProcess(["--agent", str(models[0]), "--port", port], start_timeout=60).start()
    write_recording(tmp_path / "old", road_frames(2, seed=9))
    with pytest.raises(BridgeError, match="already holds a recording"):  # refused before it listens
        ServerProcess(["--agent", str(models[0]), "--record", str(tmp_path / "old")], start_timeout=60).start()
    assert len(read_recording(tmp_path / "old")) == 2


def test_unreachable_server_is_one_line_exit_2() -> None:
    res = CliRunner().invoke(main, ["sim", "connect", "--url", "http://127.0.0.1:9", "--track", "lake",
                                    "--max-seconds", "1"])
    assert res.exit_code == 2 and "cannot connect" in res.output


def test_drive_rejects_bad_arguments() -> None:
    runner = CliRunner()
    res = runner.invoke(main, ["drive", "--agent", "no-such-model"])
    assert res.exit_code == 2 and "unknown agent" in res.output
    res = runner.invoke(main, ["drive", "--agent", "dave2", "--healing", "slow"])
    assert res.exit_code == 2 and "--healing needs --monitor" in res.output
