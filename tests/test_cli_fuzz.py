"""Property: on any input file, `threshold`, `evaluate` and `monitor score` end with exit 0 or 2 (never a
traceback, exit 1) and never change their input."""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from selforacle.cli import main
from selforacle.sim.synthetic import road_frames

COLUMNS = ["loss", "frame", "misbehaviour", "run", "center", "left", "right", "steering", "throttle", "brake",
           "speed", "score", "", "x"]
CELLS = st.one_of(
    st.sampled_from(["", "0", "1", "-1", "0.5", "1e308", "1.7e308", "-1e308", "nan", "NaN", "inf", "-inf", "1e-320",
                     "true", "False", "IMG/center_000000.jpg", "abc", " 3 ", "\ufeff", "2.5e-3"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**20, 10**20).map(str),
    st.text(max_size=8),
)


@st.composite
def csv_texts(draw) -> bytes:
    header = draw(st.lists(st.sampled_from(COLUMNS), min_size=0, max_size=8))
    rows = draw(st.lists(st.lists(CELLS, min_size=0, max_size=len(header) + 2), max_size=12))
    lines = [",".join(header)] + [",".join(r) for r in rows]
    text = "\n".join(lines)
    return (b"\xef\xbb\xbf" if draw(st.booleans()) else b"") + text.encode("utf-8", "surrogatepass")


INPUTS = st.one_of(st.binary(max_size=300), csv_texts())
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.fixture(scope="module")
def monitor_file(tmp_path_factory) -> Path:
    from selforacle.monitors import make

    sae = make("sae", epochs=1, hidden=4)
    sae.fit(np.stack([sae.preprocess(f) for f in road_frames(30, seed=11)]))
    path = tmp_path_factory.mktemp("fuzz") / "sae.pt"
    sae.save(path)
    return path


def _check(args: list[str], watched: list[Path]) -> None:
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in watched}
    result = CliRunner().invoke(main, args)
    assert result.exit_code in (0, 2), (args, result.output, result.exception)
    assert "Traceback" not in result.output
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in watched} == before


@SETTINGS
@given(content=INPUTS)
def test_threshold_and_evaluate_never_crash(content: bytes) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in.csv"
        src.write_bytes(content)
        _check(["threshold", str(src), "--epsilon", "0.05", "--out", str(Path(tmp) / "t.json")], [src])
        _check(["evaluate", str(src), "--threshold", "0.1", "--out", str(Path(tmp) / "m.json"),
                "--windows", str(Path(tmp) / "w.csv")], [src])


@SETTINGS
@given(content=INPUTS)
def test_monitor_score_never_crashes(monitor_file: Path, content: bytes) -> None:
    from PIL import Image

    with tempfile.TemporaryDirectory() as tmp:
        rec = Path(tmp) / "rec"
        (rec / "IMG").mkdir(parents=True)
        Image.fromarray(road_frames(1, seed=12)[0]).save(rec / "IMG" / "center_000000.jpg")
        log = rec / "driving_log.csv"
        log.write_bytes(content)
        for skip in ([], ["--skip-bad"]):
            _check(["monitor", "score", "--monitor", str(monitor_file), "--data", str(rec),
                    "--out", str(Path(tmp) / "s.csv"), *skip], [log, monitor_file, rec / "IMG" / "center_000000.jpg"])
