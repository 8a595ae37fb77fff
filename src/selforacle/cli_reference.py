"""The command reference docs/cli.md, generated from the click command tree so that it and `--help` agree.

`python -m selforacle.cli_reference` prints it; `--write FILE` writes FILE atomically; `--check FILE` exits 1
when FILE differs from what the commands give (tests/test_cli_reference.py does the same check).
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Iterator
from pathlib import Path

import click

#: Where the reference lives in the repository, relative to its root.
REFERENCE_PATH = "docs/cli.md"
#: The command that refreshes it, quoted by the intro and by the test that finds it stale.
REFRESH_COMMAND = f"python -m selforacle.cli_reference --write {REFERENCE_PATH}"

#: Hand-written prose above the generated part.
INTRO = f"""\
# Commands

Every command of `selforacle`: its usage, what it does and every option, with the option's type or choices, its
default and its help. Back to the [README](../README.md).

This page is generated from the commands themselves, so it says what `selforacle CMD --help` says; do not edit it
by hand. After changing a command, refresh it (tests/test_cli_reference.py fails while it is stale):

```
{REFRESH_COMMAND}
```

## Conventions

- Global options come before the command: `selforacle -v CMD` also logs debug lines (files written, monitors
  loaded), `selforacle -q CMD` logs only warnings and draws no progress bars.
- Results go to stdout; notes, warnings and progress bars go to stderr.
- `--json` has one meaning everywhere: print the result as one JSON document on stdout (nothing else goes to
  stdout then); files are written with `--out FILE`. `evaluate --json FILE` and `threshold --json FILE`, the
  spellings before `--out`, still write FILE for one release, with the warning "--json FILE is deprecated, use
  --out FILE"; so a bare `--json` there goes after the CSV argument (before it, the CSV would be read as FILE).
- `--data DIR [DIR ...]`: several recording folders may follow one `--data`, or `--data` may be repeated.
- Enumerated options (`--kind`, `--track`, `--condition`, `--protocol`, `--filter`, ...) list their values in
  `--help` and below. `--kind` and `--monitors` read the monitor registry, so an installed plugin's kinds count
  too: this page lists the built-in ones, `selforacle monitor kinds` those installed.
- [design.md](design.md#files-and-inputs) says how every command treats its inputs and outputs.

## Where each area is explained

| commands | what they write | more |
|---|---|---|
| `monitor train`, `monitor kinds`, `monitor info`, `threshold` | monitor files (a gamma fit or conformal \
quantile per epsilon, the filter k); white-box kinds watch a driving model | [monitors.md](monitors.md), \
[deeproad.md](deeproad.md) |
| `monitor score`, `monitor export` | SCORES.csv, one row per frame: `run,frame,image,loss,score,alarm[,misbehaviour]`; \
TorchScript or ONNX error graphs | [monitors.md](monitors.md) |
| `sim collect`, `sim run`, `sim preview`, `sim connect` | recordings of the embedded simulator (named tracks and \
procedural roads, eight conditions and two stressors) | [simulator.md](simulator.md), \
[closed-loop.md](closed-loop.md) |
| `sdc train`, `sdc grid`, `sdc info` | driving models DAVE-2, Epoch, Chauffeur (weights shipped) and their grid of \
runs | [driving-models.md](driving-models.md) |
| `evaluate` | the paper's window labelling and metrics under three protocols | [evaluation.md](evaluation.md) |
| `study`, `report`, `demo` | a resumable study folder and its report (`report/report.md`, one self-contained \
`report/report.html`) | [evaluation.md](evaluation.md), [closed-loop.md](closed-loop.md) |
| `drive` | a socket.io server for the Udacity simulator (`pip install selforacle[udacity]`) | \
[bridge.md](bridge.md) |
"""

_TAG = re.compile(r"(`[^`]*`)")


def _text(text: str, *, in_table: bool = False) -> str:
    """Help text as Markdown: '<' outside code spans escaped (no stray HTML), '|' escaped inside a table."""
    parts = _TAG.split(text)
    out = [p if p.startswith("`") and p.endswith("`") and len(p) > 1 else p.replace("<", "&lt;") for p in parts]
    joined = "".join(out)
    return joined.replace("|", "\\|") if in_table else joined


def _code(text: str) -> str:
    """`text` as an inline code span inside a table cell."""
    return "`" + text.replace("|", "\\|") + "`"


def _paragraphs(help_text: str) -> list[str]:
    """A command's help as paragraphs, each on one line (click's `\\f` cut and `\\b` markers honoured)."""
    text = help_text.split("\f", 1)[0]
    paragraphs = []
    for block in re.split(r"\n\s*\n", text.strip()):
        lines = [line.strip() for line in block.splitlines() if line.strip() != "\b"]
        if lines:
            paragraphs.append(" ".join(line for line in lines if line))
    return paragraphs


def _commands(ctx: click.Context) -> Iterator[click.Context]:
    """`ctx` and the contexts of every visible command below it, lazy groups included, in `--help` order."""
    yield ctx
    command = ctx.command
    if isinstance(command, click.Group):
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is not None and not sub.hidden:
                yield from _commands(click.Context(sub, info_name=name, parent=ctx))


def _option_type(option: click.Option, ctx: click.Context) -> str:
    """The option's values: its choices, or its metavar with the range --help shows."""
    if option.count:
        return "count"
    if option.is_flag:
        return "flag"
    if isinstance(option.type, click.Choice):
        return "one of " + ", ".join(_code(str(c)) for c in option.type.choices)
    metavar = option.make_metavar(ctx)
    extra = option.get_help_extra(ctx)
    if "range" in extra:
        metavar = metavar.removesuffix(" RANGE")
    described = _code(metavar)
    if "range" in extra:
        described += f" in {_code(extra['range'])}"
    if option.multiple:
        described += ", repeatable"
    return described


def _option_row(option: click.Option, ctx: click.Context) -> str:
    names = ", ".join(_code(o) for o in option.opts)
    if option.secondary_opts:
        names += " / " + ", ".join(_code(o) for o in option.secondary_opts)
    extra = option.get_help_extra(ctx)
    default = "required" if option.required else _code(extra["default"]) if "default" in extra else ""
    help_text = _text(" ".join((option.help or "").split()), in_table=True)
    return f"| {names} | {_option_type(option, ctx)} | {help_text} | {default} |"


def _command_section(ctx: click.Context) -> list[str]:
    command = ctx.command
    depth = len(ctx.command_path.split()) - 1
    lines = ["#" * (2 + max(depth - 1, 0)) + f" `{ctx.command_path}`", ""]
    usage = " ".join([ctx.command_path, *command.collect_usage_pieces(ctx)])
    lines += ["```", usage, "```", ""]
    for paragraph in _paragraphs(command.help or ""):
        lines += [_text(paragraph), ""]
    if isinstance(command, click.Group):
        lines += ["| command | what it does |", "|---|---|"]
        for name in command.list_commands(ctx):
            sub = command.get_command(ctx, name)
            if sub is not None and not sub.hidden:
                path = f"{ctx.command_path} {name}"
                lines.append(f"| [`{path}`](#{path.replace(' ', '-')}) | {_summary(sub)} |")
        lines.append("")
    options = [p for p in command.params if isinstance(p, click.Option) and not p.hidden]
    if options:
        lines += ["| option | type | description | default |", "|---|---|---|---|"]
        lines += [_option_row(option, ctx) for option in options]
        lines.append("")
    return lines


def _summary(command: click.Command) -> str:
    """A command's first help paragraph, for the tables of commands."""
    paragraphs = _paragraphs(command.short_help or command.help or "")
    return _text(paragraphs[0], in_table=True) if paragraphs else ""


def cli_reference_markdown(root: click.Command | None = None, name: str = "selforacle") -> str:
    """The whole reference: the intro, then one section per command of `root` (default: `selforacle`)."""
    if root is None:
        from selforacle.cli import main as root
    # show_default=True: a default --help leaves out (no show_default on the option) is listed here too
    top = click.Context(root, info_name=name, show_default=True)
    lines = [INTRO]
    for ctx in _commands(top):
        lines += _command_section(ctx)
    return "\n".join(lines).rstrip("\n") + "\n"


def main(argv: list[str] | None = None) -> int:
    """`python -m selforacle.cli_reference [--write FILE | --check FILE]`; the exit status."""
    parser = argparse.ArgumentParser(prog="python -m selforacle.cli_reference", description=__doc__.splitlines()[0])
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--write", metavar="FILE", help=f"write the reference to FILE atomically ({REFERENCE_PATH})")
    where.add_argument("--check", metavar="FILE", help="exit 1 when FILE is not the reference the commands give")
    args = parser.parse_args(argv)
    text = cli_reference_markdown()
    if args.write:
        from selforacle.fileio import atomic_write_text

        atomic_write_text(args.write, text)
    elif args.check:
        path = Path(args.check)
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            print(f"{path} is stale: run `{REFRESH_COMMAND}`", file=sys.stderr)
            return 1
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
