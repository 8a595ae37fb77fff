"""CLI conventions: one meaning of --json, choices read from their one list, help on every
option, a global --verbose/--quiet on the `selforacle` logger."""

from __future__ import annotations

import json
import logging

import click
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.logs import LOGGER_NAME, show_progress
from selforacle.monitors import registry

DEPRECATED = "--json FILE is deprecated, use --out FILE"


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def scores_csv(tmp_path):
    rng = np.random.default_rng(0)
    misbehaviour = np.zeros(300, int)
    misbehaviour[200:205] = 1
    path = tmp_path / "SCORES.csv"
    pd.DataFrame({"run": "a", "frame": np.arange(300), "misbehaviour": misbehaviour,
                  "loss": rng.random(300)}).to_csv(path, index=False)
    return path


@pytest.fixture
def losses_csv(tmp_path):
    path = tmp_path / "losses.csv"
    pd.DataFrame({"loss": np.random.default_rng(1).gamma(4.0, 0.01, 400)}).to_csv(path, index=False)
    return path


@pytest.fixture(autouse=True)
def _restore_logger():
    """The CLI sets the `selforacle` logger's level; put it back so later tests see the library default."""
    logger = logging.getLogger(LOGGER_NAME)
    level, handlers = logger.level, list(logger.handlers)
    yield
    logger.setLevel(level)
    logger.handlers[:] = handlers


@pytest.mark.parametrize("command", ["evaluate", "threshold"])
def test_bare_json_prints_only_json_on_stdout_and_out_writes_the_same(command, scores_csv, losses_csv, tmp_path):
    source, value = (scores_csv, ["--threshold", "0.9"]) if command == "evaluate" else (losses_csv, ["--epsilon", "0.05"])
    printed = run(command, source, *value, "--json")
    assert printed.exit_code == 0, printed.output
    shown = json.loads(printed.stdout)  # stdout is the JSON document alone; the summary went to stderr
    assert printed.stderr.strip() and DEPRECATED not in printed.stderr
    out = tmp_path / "out.json"
    written = run(command, source, *value, "--out", out)
    assert written.exit_code == 0, written.output
    assert json.loads(out.read_text()) == shown
    assert "{" not in written.stdout and DEPRECATED not in written.output


@pytest.mark.parametrize("command", ["evaluate", "threshold"])
def test_json_file_still_writes_the_file_with_one_deprecation_line(command, scores_csv, losses_csv, tmp_path):
    source, value = (scores_csv, ["--threshold", "0.9"]) if command == "evaluate" else (losses_csv, ["--epsilon", "0.05"])
    old = tmp_path / "old.json"
    result = run(command, source, *value, "--json", old)
    assert result.exit_code == 0, result.output
    assert [line for line in result.stderr.splitlines() if "deprecated" in line] == [f"warning: {DEPRECATED}"]
    new = tmp_path / "new.json"
    assert run(command, source, *value, "--out", new).exit_code == 0
    assert json.loads(old.read_text()) == json.loads(new.read_text())
    refused = run(command, source, *value, "--json", old, "--out", new)  # two spellings of one file
    assert refused.exit_code == 2 and "not both" in refused.output
    missing = run(command, source, *value)
    assert missing.exit_code == 2 and "--out FILE" in missing.output


def test_deprecated_json_file_is_still_checked_as_an_output(scores_csv):
    result = run("evaluate", scores_csv, "--threshold", "0.9", "--json", scores_csv)
    assert result.exit_code == 2
    assert "--json" in result.stderr.splitlines()[-1] and "SCORES_CSV" in result.stderr.splitlines()[-1]


def _commands(command: click.Command, path: tuple[str, ...] = ("selforacle",)):
    """(command path, command) for the whole tree, lazy commands included."""
    yield " ".join(path), command
    if isinstance(command, click.Group):
        ctx = click.Context(main)
        for name in command.list_commands(ctx):
            yield from _commands(command.get_command(ctx, name), (*path, name))


def _options():
    """(command path, option) for every option of the tree."""
    for path, command in _commands(main):
        for param in command.params:
            if isinstance(param, click.Option):
                yield path, param


def test_every_command_and_option_has_help():
    commands = dict(_commands(main))
    assert {"selforacle monitor train", "selforacle sim run", "selforacle study", "selforacle drive"} <= set(commands)
    assert [path for path, cmd in commands.items() if not (cmd.help or "").strip()] == []
    options = list(_options())
    assert len(options) > 100  # the walk reached the lazy commands
    assert [f"{path} {'/'.join(opt.opts)}" for path, opt in options if not (opt.help or "").strip()] == []


def test_every_json_option_prints_json_or_is_the_deprecated_file_spelling():
    for path, opt in _options():
        if "--json" in opt.opts:
            assert opt.is_flag or opt.flag_value == "-", path  # bare --json always means: print JSON
            assert "stdout" in opt.help or "JSON" in opt.help, path


def test_kind_choices_are_the_registry_read_when_used(monkeypatch, tmp_path):
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    registry.register("late-kind", "selforacle.monitors.sae:SAE", description="registered after import")
    help_text = run("monitor", "train", "--help").output
    assert "late-kind" in help_text.replace("\n", "").replace(" ", "")
    listed = run("monitor", "kinds", "--json")
    assert [r["kind"] for r in json.loads(listed.stdout)] == list(registry.kinds())
    refused = run("monitor", "train", "--kind", "sea", "--data", tmp_path, "--out", tmp_path / "m.pt")
    assert refused.exit_code == 2
    assert "unknown monitor kind 'sea'" in refused.output and "late-kind" in refused.output
    assert "did you mean 'sae'" in refused.output


@pytest.mark.parametrize("option, value, listed", [
    ("--track", "desert", "lake, jungle, mountain"),
    ("--condition", "haze", "daynight+fog"),
])
def test_track_and_condition_are_choices(option, value, listed, tmp_path):
    args = {"--track": "lake", "--condition": "nominal", option: value}
    result = run("sim", "preview", *(x for kv in args.items() for x in kv), "--out", tmp_path / "p.png")
    assert result.exit_code == 2 and listed in result.output
    assert not (tmp_path / "p.png").exists()


def test_quiet_silences_info_lines_and_verbose_adds_debug_lines(scores_csv, tmp_path):
    out = tmp_path / "m.json"
    default = run("evaluate", scores_csv, "--threshold", "0.9", "--out", out, "--json")
    assert "strict protocol" in default.stderr and "characters)" not in default.stderr
    quiet = run("-q", "evaluate", scores_csv, "--threshold", "0.9", "--out", out, "--json")
    assert quiet.exit_code == 0 and quiet.stderr == ""
    assert json.loads(quiet.stdout) == json.loads(default.stdout)  # results are not silenced
    verbose = run("--verbose", "evaluate", scores_csv, "--threshold", "0.9", "--out", out, "--json")
    assert "strict protocol" in verbose.stderr and f"wrote {out} (" in verbose.stderr  # fileio's debug line
    assert run("-v", "-q", "evaluate", scores_csv, "--threshold", "1", "--json").exit_code == 2


def test_quiet_turns_the_progress_bars_off():
    assert show_progress()  # the package used as a library: bars on
    run("-q", "monitor", "kinds")
    assert not show_progress()
    run("monitor", "kinds")
    assert show_progress()


def test_deprecation_warning_shows_under_quiet(losses_csv, tmp_path):
    result = run("--quiet", "threshold", losses_csv, "--epsilon", "0.05", "--json", tmp_path / "t.json")
    assert result.exit_code == 0 and DEPRECATED in result.stderr
