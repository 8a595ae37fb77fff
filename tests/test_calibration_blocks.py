"""A calibration split spread over a recording (`calibration_blocks`), and the recommended monitor's line."""

from __future__ import annotations

import json
import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.cli import main
from selforacle.errors import DataError, SelfOracleError
from selforacle.monitors import make, spec
from selforacle.monitors.calibration import calibration_mask

ROOT = Path(__file__).resolve().parent.parent


@settings(deadline=None, max_examples=60)
@given(n=st.integers(1, 400), split=st.floats(0.0, 0.9), blocks=st.integers(1, 12))
def test_each_block_holds_out_its_last_frames(n, split, blocks):
    mask = calibration_mask(np.zeros(n, dtype=np.int64), split, blocks)
    edges = np.round(np.linspace(0, n, min(blocks, n) + 1)).astype(int)
    assert mask.sum() == sum(int(round((b - a) * split)) for a, b in zip(edges[:-1], edges[1:], strict=True))
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        segment = mask[a:b]
        k = int(segment.sum())
        assert not segment[:len(segment) - k].any() and segment[len(segment) - k:].all()


@settings(deadline=None, max_examples=60)
@given(n=st.integers(1, 300), split=st.floats(0.0, 0.9))
def test_one_block_is_the_end_of_each_run(n, split):
    groups = np.repeat([0, 1], n)
    mask = calibration_mask(groups, split, 1)
    n_cal = int(round(n * split))
    for g in (0, 1):
        run = mask[groups == g]
        assert run.sum() == n_cal and (n_cal == 0 or run[-n_cal:].all())


def test_blocks_spread_the_split_over_the_run():
    mask = calibration_mask(np.zeros(1000, dtype=np.int64), 0.2, 5)
    assert mask.sum() == 200
    assert [int(mask[i:i + 200].sum()) for i in range(0, 1000, 200)] == [40] * 5
    assert not calibration_mask(np.zeros(1000, dtype=np.int64), 0.2, 1)[:800].any()


def test_fit_uses_the_blocks(nominal_frames):
    prepared = np.stack([make("sae").preprocess(f) for f in nominal_frames[:100]])
    m = make("sae", epochs=1, batch_size=32, calibration_blocks=4).fit(prepared)
    assert m.training_["calibration_frames"] == 20 and m.training_["training_frames"] == 80
    with pytest.raises(DataError, match="calibration_blocks"):
        make("sae", epochs=1, calibration_blocks=0).fit(prepared)


def test_cli_keeps_the_kinds_blocks_unless_given(nominal_recording, tmp_path):
    runner = CliRunner()
    for extra, want in (([], spec("sae-anisotropy").kwargs["calibration_blocks"]), (["--calibration-blocks", "2"], 2)):
        out = tmp_path / f"m{want}.pt"
        result = runner.invoke(main, ["monitor", "train", "--kind", "sae-anisotropy", "--data", str(nominal_recording),
                                      "--out", str(out), "--epochs", "1", *extra])
        assert result.exit_code == 0, result.output
        info = json.loads(runner.invoke(main, ["monitor", "info", str(out), "--json"]).output)
        assert info["params"]["calibration_blocks"] == want


def readme_train_line() -> list[str]:
    """The one `selforacle monitor train` line of the README's recommended-monitor section, as arguments."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("\n## Recommended monitor\n", 1)[1].split("\n## ", 1)[0]
    lines = [ln for ln in section.splitlines() if ln.startswith("selforacle monitor train ")]
    assert len(lines) == 1, lines
    return shlex.split(lines[0])[3:]


def test_readme_recommended_line_is_the_registry_kind():
    args = readme_train_line()
    from selforacle.commands.monitor import train

    ctx = train.make_context("train", list(args), resilient_parsing=True)  # every option exists and parses
    given = {k: v for k, v in ctx.params.items() if k in ("score_option", "tails", "calibration_blocks",
                                                          "threshold_method", "kind")}
    recommended = spec("sae-camera")
    assert spec(given["kind"]).entry_point == recommended.entry_point
    stated = {"scoring": given["score_option"], "tails": given["tails"],
              "calibration_blocks": given["calibration_blocks"], "threshold_method": given["threshold_method"]}
    assert {k: v for k, v in stated.items() if v is not None} == recommended.kwargs


def test_readme_options_are_all_named():
    args = readme_train_line()
    named = {a for a in args if a.startswith("--")}
    assert {"--kind", "--score", "--tails", "--data", "--out"} <= named
    assert all(re.fullmatch(r"--[a-z-]+", a) for a in named)


def test_corruption_benchmark_says_how_to_install(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    monkeypatch.setitem(sys.modules, "imagecorruptions", None)  # import fails as if not installed
    from benchmarks.corruption_validation import corruptor

    with pytest.raises(SelfOracleError, match=r"selforacle\[bench\]"):
        corruptor()


def test_corruption_criterion(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))
    from benchmarks.corruption_validation import CORRUPTIONS, SEVERITIES, meets

    aucs = {(c, s): 1.0 for c in CORRUPTIONS for s in SEVERITIES}
    assert meets(aucs, 0.05) and not meets(aucs, 0.08)
    assert meets(aucs | {("gaussian_noise", 3): 0.5}, 0.05)  # noise is reported, not part of the criterion
    assert not meets(aucs | {("fog", 3): 0.949}, 0.05)
    assert not meets(aucs | {("pixelate", 1): 0.79}, 0.05)
    assert meets(aucs | {("pixelate", 2): 0.79}, 0.05)


@given(st.lists(st.booleans(), min_size=1, max_size=60))
def test_the_in_place_split_gives_each_part_in_order_and_puts_every_row_back(mask: list[bool]) -> None:
    from selforacle.monitors.calibration import split_in_place

    calibration = np.array(mask)
    frames = np.arange(len(mask) * 6, dtype=np.uint8).reshape(len(mask), 1, 2, 3)
    before = frames.copy()
    with split_in_place(frames, calibration) as (train, cal):
        np.testing.assert_array_equal(train, before[~calibration])
        np.testing.assert_array_equal(cal, before[calibration])
        assert train.base is not None and cal.base is not None  # views, not copies
    np.testing.assert_array_equal(frames, before)


def test_the_in_place_split_puts_the_rows_back_when_the_fit_fails() -> None:
    from selforacle.monitors.calibration import split_in_place

    frames = np.arange(24, dtype=np.uint8).reshape(4, 1, 2, 3)
    before = frames.copy()
    with pytest.raises(RuntimeError), split_in_place(frames, np.array([True, False, True, False])):
        raise RuntimeError("fit failed")
    np.testing.assert_array_equal(frames, before)
    frames.flags.writeable = False  # a read-only array is split into copies and never written
    with split_in_place(frames, np.array([True, False, True, False])) as (train, cal):
        np.testing.assert_array_equal(train, before[[1, 3]])
