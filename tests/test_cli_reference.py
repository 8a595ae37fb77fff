"""docs/cli.md is the reference the commands give: regenerated here and compared with the committed file."""

from __future__ import annotations

import difflib
from pathlib import Path

import click

from selforacle import cli_reference
from selforacle.cli import main
from selforacle.cli_reference import REFRESH_COMMAND, cli_reference_markdown

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / cli_reference.REFERENCE_PATH


def _commands(command: click.Command, ctx: click.Context):
    yield ctx.command_path, command, ctx
    if isinstance(command, click.Group):
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            yield from _commands(sub, click.Context(sub, info_name=name, parent=ctx))


def _sections(text: str) -> dict[str, str]:
    """Command path -> the Markdown of its section (from its heading to the next heading)."""
    sections: dict[str, str] = {}
    current = None
    for line in text.splitlines():
        if line.startswith("#") and line.rstrip().endswith("`") and "`selforacle" in line:
            current = line.split("`")[1]
            sections[current] = ""
        elif current is not None:
            sections[current] += line + "\n"
    return sections


def test_committed_reference_is_the_generated_one():
    expected = cli_reference_markdown()
    committed = REFERENCE.read_text(encoding="utf-8") if REFERENCE.is_file() else ""
    if committed != expected:
        diff = difflib.unified_diff(committed.splitlines(), expected.splitlines(), "docs/cli.md (committed)",
                                    "docs/cli.md (from the commands)", lineterm="", n=1)
        raise AssertionError(f"docs/cli.md is stale: refresh it with `{REFRESH_COMMAND}`\n"
                             + "\n".join(list(diff)[:60]))


def test_reference_has_every_command_its_usage_and_every_option():
    sections = _sections(cli_reference_markdown())
    walked = list(_commands(main, click.Context(main, info_name="selforacle")))
    assert {"selforacle monitor train", "selforacle sim run", "selforacle study", "selforacle drive"} <= set(sections)
    assert sorted(sections) == sorted(path for path, _, _ in walked)
    for path, command, ctx in walked:
        section = sections[path]
        usage = " ".join([path, *command.collect_usage_pieces(ctx)])
        assert f"```\n{usage}\n```" in section, path
        for param in command.params:
            if isinstance(param, click.Option) and not param.hidden:
                row = next((line for line in section.splitlines() if line.startswith(f"| `{param.opts[0]}`")), None)
                assert row is not None, f"{path} {param.opts[0]}"
                if isinstance(param.type, click.Choice):
                    assert all(f"`{c}`" in row for c in param.type.choices), f"{path} {param.opts[0]}"


def test_markdown_escapes_html_and_table_pipes_but_not_code_spans():
    assert cli_reference._text("a <kind>-trend, `<x>`") == "a &lt;kind>-trend, `<x>`"
    assert cli_reference._text("mse|ssim", in_table=True) == "mse\\|ssim"
    assert cli_reference._paragraphs("One\nline.\n\n\b\nTwo.\f hidden") == ["One line.", "Two."]


def test_write_and_check(tmp_path, capsys):
    out = tmp_path / "cli.md"
    assert cli_reference.main(["--check", str(out)]) == 1  # missing
    assert REFRESH_COMMAND in capsys.readouterr().err
    assert cli_reference.main(["--write", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == cli_reference_markdown()
    assert cli_reference.main(["--check", str(out)]) == 0
    out.write_text(out.read_text(encoding="utf-8") + "edited by hand\n", encoding="utf-8")
    assert cli_reference.main(["--check", str(out)]) == 1
