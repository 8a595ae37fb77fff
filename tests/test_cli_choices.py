"""Every enumerated option lists its values in `--help`: a click.Choice shows its choices, and an option whose
values are checked in the command (comma-separated lists, track forms, registry kinds) names them in its help."""

from __future__ import annotations

import re

import click
import pytest
from click.testing import CliRunner

from selforacle.cli import main
from selforacle.commands import TrackName

TOKEN_SEPARATORS = re.compile(r"[\s\[\]|,;()'\"`.]+")
OPTION_NAME = re.compile(r"(?<![\w-])--?[a-z][\w-]*")


def _commands(command: click.Command, path: tuple[str, ...] = ()):
    yield path, command
    if isinstance(command, click.Group):
        ctx = click.Context(main)
        for name in command.list_commands(ctx):
            yield from _commands(command.get_command(ctx, name), (*path, name))


def _options(kind: type):
    """(command path, option) for every option of the tree whose type is a `kind`."""
    for path, command in _commands(main):
        for param in command.params:
            if isinstance(param, click.Option) and isinstance(param.type, kind):
                yield path, param


def help_line(path: tuple[str, ...], option: str) -> set[str]:
    """The words of `option`'s entry in `selforacle PATH --help` (a wide terminal: no wrapped lines)."""
    result = CliRunner().invoke(main, [*path, "--help"], terminal_width=100_000)
    assert result.exit_code == 0, result.output
    entry: list[str] | None = None
    for line in result.output.splitlines():
        if line.startswith("  -"):  # an option's first line: its names, then its help here or on the next line
            if entry is not None:
                break
            if option in OPTION_NAME.findall(line.strip().split("  ")[0]):
                entry = [line]
        elif entry is not None and line.startswith("   "):
            entry.append(line)
        elif entry is not None:
            break
    assert entry is not None, f"selforacle {' '.join(path)} --help has no entry for {option}"
    return set(TOKEN_SEPARATORS.split(" ".join(entry)))


def test_the_walk_reaches_the_lazy_commands():
    paths = {" ".join(path) for path, _ in _options(click.Choice)}
    assert {"monitor train", "sim run", "study", "evaluate", "drive", "sdc grid"} <= paths


@pytest.mark.parametrize("path, option", [(p, o) for p, o in _options(click.Choice)],
                         ids=lambda v: " ".join(v) if isinstance(v, tuple) else v.opts[0])
def test_every_choice_option_lists_its_choices_in_help(path, option):
    words = help_line(path, option.opts[0])
    assert set(option.type.choices) <= words, (path, option.opts[0], set(option.type.choices) - words)


@pytest.mark.parametrize("path, option", [(p, o) for p, o in _options(TrackName)],
                         ids=lambda v: " ".join(v) if isinstance(v, tuple) else v.opts[0])
def test_every_track_option_names_the_tracks_and_the_road_form(path, option):
    from selforacle.sim.tracks import TRACKS

    assert {*TRACKS, "road:SEED"} <= help_line(path, option.opts[0])


def _conditions() -> set[str]:
    from selforacle.sim.conditions import ALL_CONDITIONS

    return set(ALL_CONDITIONS)


def _stressors() -> set[str]:
    from selforacle.sim.conditions import STRESSORS

    return set(STRESSORS)


def _tracks() -> set[str]:
    from selforacle.sim.tracks import TRACKS

    return {*TRACKS, "road:SEED"}


def _study_monitors() -> set[str]:
    from selforacle.study import study_choices

    return set(study_choices())


def _references() -> set[str]:
    from selforacle.study.online import REFERENCES

    return set(REFERENCES)


def _models() -> set[str]:
    from selforacle.sdc.models import MODELS

    return set(MODELS)


def _measures() -> set[str]:
    from selforacle.monitors.scores import MEASURES

    return {*MEASURES, "mean", "derivative"}


def _formats() -> set[str]:
    from selforacle.commands.report import FORMAT_NAMES

    return set(FORMAT_NAMES)


#: Options whose values the command checks itself (not a click.Choice): where they come from.
CHECKED_IN_THE_COMMAND = [
    ("study", "--conditions", _conditions),
    ("study", "--stressors", _stressors),
    ("study", "--tracks", _tracks),
    ("study", "--test-tracks", lambda: {"--tracks"}),
    ("study", "--monitors", _study_monitors),
    ("study", "--healing-monitors", lambda: {*_references(), "--monitors"}),
    ("study", "--models", _models),
    ("sdc grid", "--tracks", _tracks),
    ("sdc grid", "--conditions", lambda: {*_conditions(), "all"}),
    ("sdc grid", "--directions", lambda: {"normal", "reverse"}),
    ("sdc grid", "--models", _models),
    ("sim run", "--agent", lambda: {*_models(), "expert", "constant:STEERING"}),
    ("sim run", "--cameras", lambda: {"center", "left", "right"}),
    ("drive", "--agent", _models),
    ("monitor train", "--driving-model", _models),
    ("monitor train", "--score", _measures),
    ("report", "--format", _formats),
]


@pytest.mark.parametrize("path, option, values", CHECKED_IN_THE_COMMAND, ids=lambda v: v if isinstance(v, str) else "")
def test_options_checked_in_the_command_name_their_values_in_help(path, option, values):
    words = help_line(tuple(path.split()), option)
    assert values() <= words, values() - words


@pytest.mark.parametrize("path", ["monitor train", "study"])
def test_deeproad_standin_choices_are_the_documented_standins(path):
    from selforacle.monitors.deeproad import STANDINS

    command = main
    for name in path.split():
        command = command.get_command(click.Context(main), name)
    option = next(p for p in command.params if p.name == "deeproad_standin")
    assert tuple(option.type.choices) == tuple(STANDINS)


def test_study_rejects_an_unknown_standin_before_any_work(tmp_path):
    result = CliRunner().invoke(main, ["study", "--out", str(tmp_path / "s"), "--deeproad-standin", "vgg16"])
    assert result.exit_code == 2 and "random-vgg19" in result.output
    assert not (tmp_path / "s").exists()
