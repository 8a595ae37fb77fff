"""Hardening: no command destroys its own input, fails only after the work, or trusts an inconsistent
file; every case ends in exit status 2 with one line naming the file and the problem, inputs unchanged."""

from __future__ import annotations

import hashlib
import json
import logging
import os

import numpy as np
import pandas as pd
import pytest
import torch
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.fileio import atomic_write_text, replacing, temp_prefix
from selforacle.sim.synthetic import road_frames, write_recording


def digest(*paths) -> dict[str, str]:
    """sha256 of every file under the given files/folders."""
    out = {}
    for p in paths:
        files = [p] if p.is_file() else sorted(q for q in p.rglob("*") if q.is_file())
        for f in files:
            out[str(f)] = hashlib.sha256(f.read_bytes()).hexdigest()
    return out


def run(*args: str):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_refused(result, *words: str) -> None:
    """Exit 2 with exactly one line that contains `words`."""
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1, result.output
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture(scope="module")
def monitor_file(tmp_path_factory):
    """A real SAE monitor file (1 epoch on 40 synthetic frames)."""
    from selforacle.monitors import make

    sae = make("sae", epochs=1, hidden=8)
    sae.fit(np.stack([sae.preprocess(f) for f in road_frames(40, seed=3)]))
    path = tmp_path_factory.mktemp("mon") / "sae.pt"
    sae.save(path)
    return path


@pytest.fixture()
def rec(tmp_path):
    root = tmp_path / "rec"
    write_recording(root, road_frames(12, seed=4), misbehaviour=np.zeros(12, dtype=int))
    return root


def scores_csv(path, n=60):
    rng = np.random.default_rng(0)
    pd.DataFrame({"run": "r", "frame": np.arange(n), "misbehaviour": (np.arange(n) > n - 5).astype(int),
                  "loss": rng.gamma(4, 0.01, n)}).to_csv(path, index=False)
    return path


# -- 1. outputs that would overwrite inputs ------------------------------------------------------------------
def test_score_out_into_the_recording_is_refused(monitor_file, rec):
    before = digest(rec, monitor_file)
    assert_refused(run("monitor", "score", "--monitor", monitor_file, "--data", rec,
                       "--out", rec / "driving_log.csv"), "--out", "input recording")
    assert_refused(run("monitor", "score", "--monitor", monitor_file, "--data", rec, "--out", monitor_file),
                   "--out", "--monitor")
    assert digest(rec, monitor_file) == before


def test_train_out_into_the_recording_is_refused(rec):
    before = digest(rec)
    assert_refused(run("monitor", "train", "--kind", "sae", "--data", rec, "--out", rec / "driving_log.csv"),
                   "input recording")
    assert digest(rec) == before


def test_evaluate_and_threshold_never_overwrite_their_input(tmp_path):
    s = scores_csv(tmp_path / "s.csv")
    before = digest(s)
    assert_refused(run("evaluate", s, "--threshold", "0.1", "--out", s), "--out", "SCORES_CSV")
    assert_refused(run("threshold", s, "--epsilon", "0.05", "--out", s), "--out", "LOSSES_CSV")
    same = tmp_path / "same.out"
    assert_refused(run("evaluate", s, "--threshold", "0.1", "--out", same, "--windows", same),
                   "--windows", "--out")
    assert digest(s) == before and not same.exists()


def test_a_symlinked_output_to_an_input_is_refused(tmp_path):
    s = scores_csv(tmp_path / "s.csv")
    (tmp_path / "link.json").symlink_to(s)
    assert_refused(run("threshold", s, "--epsilon", "0.05", "--out", tmp_path / "link.json"), "LOSSES_CSV")


# -- 2. unwritable outputs are found before any work -----------------------------------------------------------
def test_an_output_under_a_file_is_refused_before_training(rec, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    result = run("monitor", "train", "--kind", "sae", "--data", rec, "--out", afile / "m.pt")
    assert_refused(result, "afile", "is a file")
    assert "frames loaded" not in result.output  # refused before any loading or training


def test_a_legal_long_name_is_written(tmp_path):
    s = scores_csv(tmp_path / "s.csv")
    out = tmp_path / ("t" * 240 + ".json")
    result = run("threshold", s, "--epsilon", "0.05", "--column", "loss", "--out", out)
    assert result.exit_code == 0, result.output
    assert json.loads(out.read_text())["epsilon"] == 0.05
    assert len(temp_prefix(out.name)) < 70


def test_too_long_names_and_paths_are_one_line(tmp_path, monitor_file):
    s = scores_csv(tmp_path / "s.csv")
    assert_refused(run("threshold", s, "--epsilon", "0.05", "--out", tmp_path / ("n" * 300)), "too long")
    deep = tmp_path.joinpath(*["d" * 200] * 30)
    assert_refused(run("monitor", "score", "--monitor", monitor_file, "--data", deep, "--out", tmp_path / "o.csv"),
                   "not found")
    assert_refused(run("monitor", "score", "--monitor", monitor_file, "--data", tmp_path / ("x" * 300),
                       "--out", tmp_path / "o.csv"), "not found")


# -- 3. inconsistent monitor and driving-model files ----------------------------------------------------------
def _mutate(src, dst, change):
    payload = torch.load(src, weights_only=True)
    change(payload)
    torch.save(payload, dst)
    return dst


def _shrink(p):
    key = next(iter(p["state"]["net"]))
    p["state"]["net"][key] = p["state"]["net"][key][:1]


MONITOR_DAMAGE = {
    "kind": lambda p: p.update(kind="vae"),
    "state.net": _shrink,
    "state": lambda p: p.pop("state"),
    "gamma": lambda p: p.pop("gamma"),
    "filter_k": lambda p: p.update(filter_k=0),
    "params.hidden": lambda p: p["params"].update(hidden=1_000_000),
    "gamma.shape": lambda p: p["gamma"].update(shape=float("nan")),
    "gamma.scale": lambda p: p["gamma"].update(scale=-1.0),
    "params.height": lambda p: p["params"].update(height=10**9),
    "thresholds[0]": lambda p: p["thresholds"].__setitem__(0, [0.1, float("inf")]),
    "params.bogus": lambda p: p["params"].update(bogus=1),
}


@pytest.mark.parametrize("field", list(MONITOR_DAMAGE))
def test_inconsistent_monitor_files_exit_2_naming_the_field(monitor_file, tmp_path, field):
    bad = _mutate(monitor_file, tmp_path / "bad.pt", MONITOR_DAMAGE[field])
    before = digest(bad)
    result = run("monitor", "info", bad)
    assert_refused(result, str(bad), field.split(".")[0].split("[")[0])
    if field != "params.bogus":
        assert field.split("[")[0] in result.output
    if field in ("gamma", "state", "params.bogus", "thresholds[0]", "state.net"):  # every refusal: how to retrain
        assert "train it again with `selforacle monitor train" in result.output
    assert digest(bad) == before


#: Kinds that take an SAE's parameters and network as they are (they score the same network differently).
SAE_LIKE = {"sae", "sae-gradient", "sae-anisotropy"}


@pytest.mark.parametrize("kind", ["dae", "cae", "vae", "lstm", "deeproad", "vae-mahalanobis", "mcdropout",
                                  "ensemble", "attention", "attention-derivative"])
def test_a_kind_that_does_not_match_the_parameters_exits_2_in_one_line(monitor_file, tmp_path, kind):
    from selforacle.monitors import kinds

    assert kind in kinds() and kind not in SAE_LIKE
    bad = _mutate(monitor_file, tmp_path / "bad.pt", lambda p: p.update(kind=kind))
    result = run("monitor", "info", bad)
    assert_refused(result, str(bad), "field '")
    assert "Traceback" not in result.output and "not iterable" not in result.output


def test_an_lstm_file_with_an_sae_network_names_the_network(monitor_file, tmp_path):
    bad = _mutate(monitor_file, tmp_path / "bad.pt", lambda p: p.update(kind="lstm"))
    assert_refused(run("monitor", "info", bad), "field 'state.net'", "kind 'lstm'")


def test_a_dae_file_with_an_sae_hidden_size_names_params_hidden(monitor_file, tmp_path):
    bad = _mutate(monitor_file, tmp_path / "bad.pt", lambda p: p.update(kind="dae"))
    assert_refused(run("monitor", "info", bad), "field 'params.hidden'", "must be a list", "got int 8")


WRONG_TYPES = {"hidden": [8], "augment": "yes", "filter": 3, "scoring": 1.5, "learning_rate": "fast",
               "trend_window": 2.5, "epochs": None, "threshold_method": ["gamma"], "crop_top": True}


@pytest.mark.parametrize("name", list(WRONG_TYPES))
def test_parameters_of_the_wrong_type_exit_2_naming_the_parameter(monitor_file, tmp_path, name):
    bad = _mutate(monitor_file, tmp_path / "bad.pt", lambda p: p["params"].update({name: WRONG_TYPES[name]}))
    assert_refused(run("monitor", "info", bad), str(bad), "field 'params")


def test_a_value_outside_the_kinds_choices_is_refused_at_load(monitor_file, tmp_path):
    bad = _mutate(monitor_file, tmp_path / "bad.pt", lambda p: p["params"].update(filter="median"))
    assert_refused(run("monitor", "info", bad), "field 'params'", "filter must be one of")


def test_a_valid_monitor_file_still_loads_and_info_prints_the_files_version(monitor_file, tmp_path):
    assert run("monitor", "info", monitor_file).exit_code == 0
    old = _mutate(monitor_file, tmp_path / "v0.pt", lambda p: p.update(format_version=0))
    result = run("monitor", "info", old)
    assert result.exit_code == 0, result.output
    assert "format version 0" in result.output
    assert json.loads(run("monitor", "info", old, "--json").output)["format_version"] == 0


def _shrink_model(p):
    key = next(iter(p["state_dict"]))
    p["state_dict"][key] = p["state_dict"][key][:1]


MODEL_DAMAGE = {
    "params.dropout": lambda p: p["params"].update(dropout=2.0),
    "params.nonsense": lambda p: p["params"].update(nonsense=3),
    "state_dict": lambda p: p.pop("state_dict"),
    "state_dict.": _shrink_model,
    "preprocessing.height": lambda p: p["preprocessing"].update(height=10**6),
}


@pytest.mark.parametrize("field", list(MODEL_DAMAGE))
def test_inconsistent_driving_model_files_exit_2_naming_the_field(tmp_path, field):
    from selforacle.sdc.weights import default_weights_path

    bad = _mutate(default_weights_path("dave2"), tmp_path / "bad.pt", MODEL_DAMAGE[field])
    assert_refused(run("sdc", "info", bad), str(bad), field)
    assert run("sdc", "info", "dave2").exit_code == 0  # the shipped file still loads


# -- 4. the bridge under a flood of out-of-range packets -----------------------------------------------------
def _frame_packet(speed: str) -> dict:
    from selforacle.bridge.protocol import encode_telemetry

    packet = encode_telemetry(np.zeros((160, 320, 3), dtype=np.uint8), 0.0, 0.1, 5.0)
    packet["speed"] = speed
    return packet


class Ticking:
    """A clock that advances `step` seconds each time it is read (a packet every `step` s, on any machine)."""

    def __init__(self, step: float) -> None:
        self.now, self.step = 0.0, step

    def __call__(self) -> float:
        self.now += self.step
        return self.now


def test_a_flood_of_out_of_range_packets_logs_a_few_lines_and_the_bridge_still_answers(caplog):
    from selforacle.bridge.server import Bridge

    bridge = Bridge(lambda frame, info: (0.25, 0.5 - info["speed"] * 0.01))
    bridge._log_malformed.clock = Ticking(0.02)  # 1,000 packets in 20 s
    flood = _frame_packet("1e200")
    with caplog.at_level(logging.WARNING, logger="selforacle.bridge"):
        for _ in range(1000):
            event, reply = bridge.on_telemetry(flood)
            assert event == "steer" and reply["steering_angle"] == "0.000000"
    assert bridge.stats.malformed == 1000
    assert 15 <= len(caplog.text.splitlines()) <= 25
    assert "out of range" in caplog.records[0].getMessage()
    event, reply = bridge.on_telemetry(_frame_packet("5.0"))
    assert event == "steer" and reply["steering_angle"] == "0.250000"


def test_failing_frames_are_logged_at_most_once_a_second_with_a_count(caplog):
    from selforacle.bridge.server import Bridge, ThrottledLog

    def agent(frame, info):
        raise OverflowError("math range error")

    bridge = Bridge(agent)
    bridge._log_error.clock = Ticking(0.05)  # 300 frames in 15 s
    with caplog.at_level(logging.WARNING, logger="selforacle.bridge"):
        for _ in range(300):
            bridge.on_telemetry(_frame_packet("5.0"))
    assert bridge.stats.errors == 300
    assert sum("Traceback" in line for line in caplog.text.splitlines()) == 1  # with the first line only
    assert len(caplog.text.splitlines()) <= 40  # 4,502 lines before (a traceback per packet)
    now = [0.0]
    throttled = ThrottledLog(clock=lambda: now[0])
    with caplog.at_level(logging.WARNING, logger="selforacle.bridge"):
        caplog.clear()
        logged = [throttled(logging.WARNING, "problem") for _ in range(5)]
        now[0] = 1.5
        throttled(logging.WARNING, "problem")
    assert logged == [True, False, False, False, False]
    assert "(4 more since the last report)" in caplog.records[-1].getMessage()


# -- 5. threshold edge cases -----------------------------------------------------------------------------------
def test_threshold_edge_cases(tmp_path):
    csv = tmp_path / "l.csv"
    out = tmp_path / "t.json"
    pd.DataFrame({"loss": np.random.default_rng(1).gamma(3, 0.1, 50)}).to_csv(csv, index=False)
    assert_refused(run("threshold", csv, "--epsilon", "1e-17", "--out", out), "l.csv", "epsilon")
    csv.write_text("loss\n1.7e308\n1.6e308\n1.0e308\n")
    assert_refused(run("threshold", csv, "--epsilon", "0.05", "--out", out), "l.csv", "gamma")
    csv.write_bytes(bytes(range(256)) * 3)
    assert_refused(run("threshold", csv, "--epsilon", "0.05", "--out", out), "l.csv", "UTF-8")
    csv.write_text("loss,other\n0.1,1\n0.2\n")
    assert_refused(run("threshold", csv, "--epsilon", "0.05", "--out", out), "l.csv", "line 3")
    assert not out.exists()


def test_threshold_and_evaluate_agree_on_unscored_cells(tmp_path):
    s = scores_csv(tmp_path / "s.csv")
    table = pd.read_csv(s)
    table.loc[[3, 7, 11], "loss"] = np.nan  # what `monitor score --skip-bad` writes: empty cells
    table.to_csv(s, index=False)
    assert ",," in s.read_text() or ",\n" in s.read_text()
    result = run("threshold", s, "--epsilon", "0.05", "--out", tmp_path / "t.json")
    assert result.exit_code == 0, result.output
    assert "3 unscored" in result.output
    fit = json.loads((tmp_path / "t.json").read_text())
    assert run("evaluate", s, "--threshold", str(fit["threshold"]), "--out", tmp_path / "m.json").exit_code == 0


# -- 6. short or odd recordings ---------------------------------------------------------------------------------
def test_lstm_on_a_short_recording_is_a_clear_error(tmp_path):
    write_recording(tmp_path / "short", road_frames(5, seed=5))
    result = run("monitor", "train", "--kind", "lstm", "--data", tmp_path / "short", "--out", tmp_path / "l.pt",
                 "--epochs", "1")
    assert result.exit_code == 2, result.output
    assert "lstm" in result.output.splitlines()[-1] and "Traceback" not in result.output


def test_odd_image_size_names_file_and_row_and_skip_bad_skips_it(tmp_path, monitor_file):
    from PIL import Image

    root = tmp_path / "odd"
    write_recording(root, road_frames(6, seed=6))
    log = pd.read_csv(root / "driving_log.csv")
    Image.fromarray(np.zeros((16, 32, 3), dtype=np.uint8)).save(root / log["center"][2])
    result = run("monitor", "score", "--monitor", monitor_file, "--data", root, "--out", tmp_path / "s.csv")
    assert_refused(result, "row 3", log["center"][2].split("/")[-1])
    result = run("monitor", "score", "--monitor", monitor_file, "--data", root, "--out", tmp_path / "s.csv",
                 "--skip-bad")
    assert result.exit_code == 0, result.output
    assert pd.read_csv(tmp_path / "s.csv")["loss"].isna().sum() == 1
    Image.fromarray(np.zeros((320, 640, 3), dtype=np.uint8)).save(root / log["center"][2])
    result = run("monitor", "score", "--monitor", monitor_file, "--data", root, "--out", tmp_path / "s.csv")
    assert_refused(result, "640x320", "first frame")


def test_recording_logs_bom_header_order_missing_fields(tmp_path):
    from selforacle.data.recordings import read_recording

    root = tmp_path / "r"
    write_recording(root, road_frames(4, seed=7))
    log = pd.read_csv(root / "driving_log.csv")
    shuffled = log[["steering", "speed", "center", "throttle", "left", "right", "brake"]]
    (root / "driving_log.csv").write_bytes(b"\xef\xbb\xbf" + shuffled.to_csv(index=False).encode())
    rec = read_recording(root)
    assert list(rec.log["steering"]) == pytest.approx(list(log["steering"]))
    assert all(p is not None for p in rec.paths())
    text = shuffled.to_csv(index=False).splitlines()
    text[2] = ",".join(text[2].split(",")[:3])  # row 2 lacks its last four fields
    (root / "driving_log.csv").write_text("\n".join(text) + "\n")
    from selforacle.errors import DataError

    with pytest.raises(DataError, match="row 2: 3 fields"):
        read_recording(root)
    text = shuffled.to_csv(index=False).splitlines()
    cells = text[1].split(",")
    cells[0] = ""  # empty steering
    text[1] = ",".join(cells)
    (root / "driving_log.csv").write_text("\n".join(text) + "\n")
    assert "1 empty 'steering' cell(s) read as 0" in read_recording(root).notes[0]


def test_duplicated_rows_stay_out_of_the_calibration_split(tmp_path):
    from selforacle.monitors import make
    from selforacle.monitors.pipeline import load_training_frames

    root = tmp_path / "dup"
    write_recording(root, road_frames(10, seed=8))
    lines = (root / "driving_log.csv").read_text().splitlines()
    (root / "driving_log.csv").write_text("\n".join(lines + lines[1:4]) + "\n")  # rows 1-3 repeated at the end
    loaded = load_training_frames(make("sae"), [root])
    assert len(loaded.frames) == 10
    assert "3 duplicated row(s)" in loaded.reports[str(root)].summary()


# -- 7. debris of killed writers ------------------------------------------------------------------------------
def test_stale_temporaries_of_dead_writers_are_removed_at_the_next_write(tmp_path):
    target = tmp_path / "m.pt"
    dead = tmp_path / f"{temp_prefix(target.name)}999999-abcdef.tmp"
    dead.write_bytes(b"x" * 1000)
    alive = tmp_path / f"{temp_prefix(target.name)}{os.getpid()}-123456.tmp"
    alive.write_bytes(b"y")
    other = tmp_path / f"{temp_prefix('other.pt')}999999-abcdef.tmp"
    other.write_bytes(b"z")
    atomic_write_text(target, "new")
    assert target.read_text() == "new"
    assert not dead.exists() and alive.exists() and other.exists()
    with replacing(tmp_path / ("q" * 250)) as tmp:
        assert len(tmp.name) <= 255
        tmp.write_text("ok")


# -- 8. docs: several folders after one --data, or --data repeated ---------------------------------------------
def test_data_takes_several_folders_or_repeats(tmp_path, monitor_file):
    a, b = tmp_path / "a", tmp_path / "b"
    write_recording(a, road_frames(3, seed=9))
    write_recording(b, road_frames(4, seed=10))
    for args in (["--data", a, b], ["--data", a, "--data", b]):
        result = run("monitor", "score", "--monitor", monitor_file, *args, "--out", tmp_path / "s.csv")
        assert result.exit_code == 0, result.output
        assert list(pd.read_csv(tmp_path / "s.csv")["run"].unique()) == ["a", "b"]
    assert_refused(run("monitor", "score", "--monitor", monitor_file, "--data", a, a, "--out", tmp_path / "s.csv"),
                   "given twice")
    readme = (__import__("pathlib").Path(__file__).parents[1] / "docs" / "cli.md").read_text()
    assert "--data DIR [DIR ...]" in readme  # the command table


def test_other_commands_check_their_outputs_up_front(rec, tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("x")
    before = digest(rec)
    assert_refused(run("sdc", "train", "--model", "dave2", "--data", rec, "--out", rec / "IMG" / "m.pt"),
                   "input recording")
    assert_refused(run("sim", "collect", "--track", "lake", "--out", afile / "sub"), "is a file")
    assert_refused(run("sim", "preview", "--track", "lake", "--out", afile / "p.png"), "is a file")
    assert_refused(run("sim", "run", "--track", "lake", "--agent", "expert", "--out", afile / "r"), "is a file")
    assert digest(rec) == before and afile.read_text() == "x"


def test_training_frames_of_several_recordings_equal_their_frames_loaded_one_by_one(tmp_path):
    from selforacle.data.recordings import load_frames, read_recording
    from selforacle.errors import DataError
    from selforacle.monitors import make
    from selforacle.monitors.pipeline import load_training_frames

    roots = [tmp_path / f"r{i}" for i in range(3)]
    for i, root in enumerate(roots):
        write_recording(root, road_frames(4 + i, seed=20 + i))
    sae = make("sae")
    loaded = load_training_frames(sae, roots)
    parts = [load_frames(read_recording(r), transform=sae.preprocess)[0] for r in roots]
    np.testing.assert_array_equal(loaded.frames, np.concatenate(parts))
    assert loaded.groups.tolist() == [0] * 4 + [1] * 5 + [2] * 6
    first_half = load_training_frames(sae, roots, fraction=(0.0, 0.5))
    assert first_half.groups.tolist() == [0] * 2 + [1] * 2 + [2] * 3
    with pytest.raises(DataError, match="no recordings"):
        load_training_frames(sae, [])
