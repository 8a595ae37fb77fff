"""The README's quickstart as written: each `selforacle` line of its data block and the Table 1 command parse
against the CLI (options, choices, track names), and its Python block runs unchanged on two small recordings
named as the data block names them."""

from __future__ import annotations

import os
import re
import runpy
import shlex
from pathlib import Path

import click
import numpy as np
import pytest

from selforacle.cli import main
from selforacle.sim.synthetic import road_frames, write_recording

README = Path(__file__).resolve().parent.parent / "README.md"


def block(marker: str) -> str:
    """The fenced code block that follows `<!-- marker -->` in the README."""
    match = re.search(rf"<!-- {re.escape(marker)} -->\s*```\w*\n(.*?)```", README.read_text(), re.S)
    assert match, f"README has no block after <!-- {marker} -->"
    return match.group(1)


def selforacle_lines(text: str) -> list[list[str]]:
    """The arguments of every `selforacle ...` command of a shell block (comments dropped)."""
    commands = []
    for line in text.splitlines():
        words = shlex.split(line, comments=True)
        if words and words[0] == "selforacle":
            commands.append(words[1:])
    return commands


def parse(args: list[str]) -> click.Context:
    """Resolve a command line (no global options) down to its leaf command and parse that command's options, as
    the CLI would; click.UsageError for an unknown command, option or value."""
    ctx = click.Context(main, info_name="selforacle")
    command: click.Command = main
    rest = list(args)
    while isinstance(command, click.Group):
        assert rest, f"{args}: a group without its command"
        sub = command.get_command(ctx, rest[0])
        if sub is None:
            raise click.UsageError(f"no command {rest[0]!r}")
        ctx = click.Context(sub, info_name=rest[0], parent=ctx)
        command, rest = sub, rest[1:]
    return command.make_context(ctx.info_name, rest, parent=ctx.parent)


@pytest.mark.parametrize("marker", ["quickstart: data", "table1"])
def test_readme_commands_parse(marker: str) -> None:
    commands = selforacle_lines(block(marker))
    assert commands, f"no selforacle command in the {marker} block"
    for args in commands:
        ctx = parse(args)
        assert ctx.command.callback is not None


def test_readme_rejects_a_misspelt_option() -> None:
    """The parse above would catch a README that drifted from the CLI."""
    with pytest.raises(click.UsageError):
        parse(["sim", "collect", "--track", "lake", "--lapz", "1", "--out", "rec"])
    with pytest.raises(click.UsageError):
        parse(["sim", "collect", "--track", "lakes", "--laps", "1", "--out", "rec"])


def test_readme_quickstart_python_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = block("quickstart: data")
    outs = [a[a.index("--out") + 1] for a in selforacle_lines(data)]
    assert outs == ["rec", "rec-fog"], outs
    nominal = road_frames(60, seed=1)
    fog = (0.4 * road_frames(40, seed=2) + 0.6 * 200).astype(np.uint8)  # washed out, as fog is
    write_recording(tmp_path / "rec", nominal)
    write_recording(tmp_path / "rec-fog", fog)
    script = tmp_path / "quickstart.py"
    script.write_text(block("quickstart: python"))
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        runpy.run_path(str(script), run_name="__main__")
    finally:
        os.chdir(cwd)
    printed = capsys.readouterr().out
    match = re.search(r"(\d+) of (\d+) frames alarmed", printed)
    assert match, printed
    assert int(match.group(2)) == len(fog)
    assert int(match.group(1)) > 0  # the washed-out frames are far from the nominal ones
