"""`selforacle evaluate`: exit codes, the exact JSON keys, the windows CSV, --epsilon/--monitor."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.evaluation.metrics import METRIC_KEYS, evaluate_scores

KEYS = ["tp", "fp", "tn", "fn", "tpr", "fpr", "precision", "f1", "auc_roc", "auc_prc", "anomalous_windows",
        "normal_windows"]
#: What evaluate adds after the paper's keys.
EXTRA = ["f3", "protocol", "protocols"]


def metric_part(got: dict) -> dict:
    """Today's keys of an evaluate JSON (those `evaluate_scores` returns)."""
    return {k: got[k] for k in KEYS}


def scores_frame(n: int = 400) -> pd.DataFrame:
    rng = np.random.default_rng(0)
    m = np.zeros(n, int)
    m[200:205] = 1
    loss = rng.random(n) * 0.2
    loss[130] = 2.0
    loss[:3] = np.nan
    return pd.DataFrame({"run": "a", "frame": np.arange(n), "misbehaviour": m, "loss": loss, "image": "x.jpg"})


def run(*args: str):
    return CliRunner().invoke(main, ["evaluate", *args])


@pytest.fixture
def scores_csv(tmp_path):
    path = tmp_path / "SCORES.csv"
    df = scores_frame()
    df.sample(frac=1, random_state=1).to_csv(path, index=False)  # any row order
    return path


def test_evaluate_writes_exact_keys_and_matches_the_api(scores_csv, tmp_path):
    out, win = tmp_path / "m.json", tmp_path / "w.csv"
    res = run(str(scores_csv), "--threshold", "1.0", "--out", str(out), "--windows", str(win))
    assert res.exit_code == 0, res.output
    got = json.loads(out.read_text())
    assert list(got) == KEYS + EXTRA and list(METRIC_KEYS) == KEYS
    want, _ = evaluate_scores(scores_frame(), 1.0)
    assert metric_part(got) == want and got["protocol"] == "strict"
    assert list(got["protocols"]) == ["strict", "paper", "nominal"] and got["protocols"]["nominal"] is None
    assert got["protocols"]["strict"] == {"auc_roc": want["auc_roc"], "auc_prc": want["auc_prc"]}
    assert "nominal protocol unavailable" in res.output
    assert (got["tp"], got["fn"], got["anomalous_windows"]) == (1, 0, 1)
    windows = pd.read_csv(win)
    assert list(windows.columns) == ["run", "kind", "first_frame", "last_frame", "first_pos", "last_pos", "score",
                                     "alarm", "counted_as"]
    assert windows["counted_as"].value_counts().get("tp") == 1
    assert set(windows["alarm"]) <= {0, 1}
    assert not list(tmp_path.glob(".*.tmp"))  # atomic writes leave no temp files


def test_parameters_change_the_labelling(scores_csv, tmp_path):
    out = tmp_path / "m.json"
    assert run(str(scores_csv), "--threshold", "1", "--window", "10", "--reaction", "20", "--healing", "5",
               "--filter-k", "3", "--out", str(out)).exit_code == 0
    got = json.loads(out.read_text())
    want, _ = evaluate_scores(scores_frame(), 1.0, window=10, reaction=20, healing=5, filter_k=3)
    assert metric_part(got) == want and got["normal_windows"] > 5


def test_null_metrics_are_json_null(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("frame,misbehaviour,loss\n" + "".join(f"{i},0,0.5\n" for i in range(200)))
    out = tmp_path / "m.json"
    assert run(str(path), "--threshold", "1", "--out", str(out)).exit_code == 0
    text = out.read_text()
    got = json.loads(text)
    assert got["tpr"] is None and got["auc_roc"] is None and got["precision"] is None and got["f1"] is None
    assert got["fpr"] == 0.0 and got["tn"] == 4 and "NaN" not in text and got["f3"] is None


@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("run,frame,loss\na,0,1\n", "missing column(s) misbehaviour"),
        ("run,frame,misbehaviour,loss\na,0,0,abc\n", "line 2: column 'loss': 'abc' is not a number"),
        ("run,frame,misbehaviour,loss\na,0,0,1\na,1,0,NaN\n", "line 3: column 'loss': 'NaN' is not allowed"),
        ("run,frame,misbehaviour,loss\na,0,0,inf\n", "infinite"),
        ("run,frame,misbehaviour,loss\na,0,0,1\nb,0,0,1\na,0,1,2\n", "line 2 and line 4: duplicate frame 0"),
        ("run,frame,misbehaviour,loss\na,0,2,1\n", "'misbehaviour': '2' is not 0 or 1"),
        ("run,frame,misbehaviour,loss\na,x,0,1\n", "column 'frame'"),
        ("run,frame,misbehaviour,loss\na,0,0,1,9\n", "line 2: 5 fields"),
        ("run,frame,misbehaviour,loss\n", "no data rows"),
        ("", "empty file"),
    ],
)
def test_malformed_input_exits_2_with_one_clear_line(tmp_path, body, needle):
    path = tmp_path / "bad.csv"
    path.write_text(body)
    out = tmp_path / "m.json"
    res = run(str(path), "--threshold", "1", "--out", str(out))
    assert res.exit_code == 2
    assert needle in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1
    assert not out.exists()


def test_usage_errors_exit_2(scores_csv, tmp_path):
    out = str(tmp_path / "m.json")
    assert run(str(scores_csv), "--out", out).exit_code == 2  # no threshold
    assert run(str(scores_csv), "--threshold", "1", "--epsilon", "0.05", "--out", out).exit_code == 2
    assert run(str(scores_csv), "--epsilon", "0.05", "--out", out).exit_code == 2  # no monitor
    assert run(str(scores_csv), "--threshold", "nan", "--out", out).exit_code == 2
    assert run(str(scores_csv), "--threshold", "1", "--window", "0", "--out", out).exit_code == 2
    assert run(str(tmp_path / "missing.csv"), "--threshold", "1", "--out", out).exit_code == 2
    assert run(str(scores_csv), "--threshold", "1").exit_code == 2  # --out (or --json) is required


class FakeMonitor:
    filter_k_ = 4
    reads_telemetry = False

    def threshold(self, epsilon: float) -> float:
        return 10 * epsilon


def test_epsilon_and_monitor_with_a_fake_monitor(scores_csv, tmp_path, monkeypatch):
    import selforacle.monitors

    seen = []
    monkeypatch.setattr(selforacle.monitors, "load_monitor", lambda path: seen.append(path) or FakeMonitor())
    out, ref = tmp_path / "m.json", tmp_path / "r.json"
    res = run(str(scores_csv), "--epsilon", "0.05", "--monitor", "mon.pt", "--out", str(out))
    assert res.exit_code == 0, res.output
    assert seen == ["mon.pt"] and "theta=0.5 k=4" in res.output
    assert run(str(scores_csv), "--threshold", "0.5", "--filter-k", "4", "--out", str(ref)).exit_code == 0
    assert out.read_text() == ref.read_text()
    # --filter-k given explicitly wins over the monitor's
    res = run(str(scores_csv), "--epsilon", "0.05", "--monitor", "mon.pt", "--filter-k", "2", "--out", str(out))
    assert res.exit_code == 0 and "k=2" in res.output


def test_epsilon_and_monitor_with_a_real_monitor(scores_csv, tmp_path):
    """Runs with the real monitors package; skipped only where `load_monitor` cannot be imported."""
    try:
        from selforacle.monitors import load_monitor, make
    except ImportError:
        pytest.skip("selforacle.monitors.load_monitor not importable")
    import torch

    from selforacle.sim.synthetic import road_frames

    torch.set_num_threads(1)
    model = make("sae", epochs=1)
    frames = np.stack([model.preprocess(f) for f in road_frames(48, seed=2)])
    model.fit(frames)
    path = tmp_path / "sae.pt"
    model.save(path)
    mon = load_monitor(path)
    theta, k = mon.threshold(0.05), mon.filter_k_
    out, ref = tmp_path / "m.json", tmp_path / "r.json"
    res = run(str(scores_csv), "--epsilon", "0.05", "--monitor", str(path), "--out", str(out))
    assert res.exit_code == 0, res.output
    assert run(str(scores_csv), "--threshold", repr(theta), "--filter-k", str(k), "--out", str(ref)).exit_code == 0
    assert json.loads(out.read_text()) == json.loads(ref.read_text())
    bad = tmp_path / "not-a-monitor.pt"
    bad.write_bytes(b"junk")
    assert run(str(scores_csv), "--epsilon", "0.05", "--monitor", str(bad), "--out", str(out)).exit_code == 2


def test_root_help_lists_the_commands():
    res = CliRunner().invoke(main, ["--help"])
    assert res.exit_code == 0
    for name in ("evaluate", "study", "demo", "monitor", "threshold", "sim", "sdc", "drive"):
        assert name in res.output


def test_monitor_score_output_feeds_evaluate(tmp_path):
    """`selforacle monitor score` writes a SCORES.csv that `selforacle evaluate` reads as is."""
    try:
        from selforacle.monitors import make
        from selforacle.sim.synthetic import fog, road_frames, write_recording
    except ImportError:
        pytest.skip("selforacle.monitors not importable")
    import torch

    torch.set_num_threads(1)
    model = make("sae", epochs=1)
    model.fit(np.stack([model.preprocess(f) for f in road_frames(48, seed=2)]))
    monitor_file = tmp_path / "sae.pt"
    model.save(monitor_file)
    frames = road_frames(120, seed=3)
    frames[60:] = fog(frames[60:])
    mis = np.zeros(120, int)
    mis[90:93] = 1
    write_recording(tmp_path / "run-fog", frames, misbehaviour=mis)
    scores = tmp_path / "SCORES.csv"
    res = CliRunner().invoke(main, ["monitor", "score", "--monitor", str(monitor_file), "--data",
                                    str(tmp_path / "run-fog"), "--out", str(scores)])
    if res.exit_code != 0 and "No such command" in res.output:
        pytest.skip("selforacle monitor score not available")
    assert res.exit_code == 0, res.output
    out = tmp_path / "m.json"
    res = run(str(scores), "--epsilon", "0.05", "--monitor", str(monitor_file), "--window", "10", "--reaction",
              "10", "--healing", "10", "--out", str(out))
    assert res.exit_code == 0, res.output
    got = json.loads(out.read_text())
    assert list(got) == KEYS + EXTRA
    assert got["anomalous_windows"] == 1 and got["tp"] + got["fn"] == 1  # window [70,79] before frame 90
    assert got["normal_windows"] == 7  # frames 0..69 -> [0,9] .. [60,69]; 103..119 are healing or the tail


def nominal_frame(n: int = 300) -> pd.DataFrame:
    rng = np.random.default_rng(5)
    loss = rng.random(n) * 0.3
    loss[40:70] = 1.5  # a false alarm streak on nominal driving
    return pd.DataFrame({"run": "nom", "frame": np.arange(n), "misbehaviour": 0, "loss": loss})


def test_protocols_paper_and_nominal(scores_csv, tmp_path):
    from selforacle.evaluation.labelling import label_scores
    from selforacle.evaluation.protocols import protocol_metrics, protocol_table

    nominal_csv = tmp_path / "NOMINAL.csv"
    nominal_frame().to_csv(nominal_csv, index=False)
    out, win = tmp_path / "m.json", tmp_path / "w.csv"
    # the nominal protocol without nominal runs: exit 2, nothing written
    res = run(str(scores_csv), "--threshold", "1", "--protocol", "nominal", "--out", str(out))
    assert res.exit_code == 2 and "--nominal" in res.output and not out.exists()
    unexpected, nominal = label_scores(scores_frame()), label_scores(nominal_frame())
    for protocol in ("strict", "paper", "nominal"):
        res = run(str(scores_csv), "--threshold", "1", "--protocol", protocol, "--nominal", str(nominal_csv),
                  "--out", str(out), "--windows", str(win))
        assert res.exit_code == 0, res.output
        got = json.loads(out.read_text())
        want = protocol_metrics(protocol, protocol_table(protocol, unexpected, nominal), 1.0)
        assert list(got) == KEYS + EXTRA and got["protocol"] == protocol
        assert {k: got[k] for k in KEYS + ["f3"]} == want
        assert all(got["protocols"][p] is not None for p in ("strict", "paper", "nominal"))
        assert got["protocols"][protocol] == {"auc_roc": want["auc_roc"], "auc_prc": want["auc_prc"]}
        windows = pd.read_csv(win)
        counted = windows["counted_as"].value_counts()
        assert counted.get("fp", 0) == got["fp"] and counted.get("tn", 0) == got["tn"]
        if protocol == "nominal":
            assert (windows["run"] == "nominal/nom").sum() == got["normal_windows"] and got["fp"] >= 1
            assert "suppressed" not in set(windows["counted_as"])
