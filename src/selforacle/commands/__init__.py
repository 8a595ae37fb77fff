"""Click command groups, one module per pipeline stage; `selforacle.cli` loads them lazily."""

from __future__ import annotations

import functools
import logging
import shlex
import sys
from collections.abc import Callable, Sequence
from typing import Any

import click

from selforacle.errors import SelfOracleError, UnknownIdError


def exits_cleanly(func: Callable[..., Any]) -> Callable[..., Any]:
    """Turn SelfOracle's errors into one line on stderr and exit status 2 (bad input), never a traceback.

    An OSError that no check foresaw (a path the system refuses, a full disk) is also one line and status 2.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except SelfOracleError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)
        except OSError as exc:
            click.echo(f"error: {exc}".splitlines()[0], err=True)
            sys.exit(2)

    return wrapper


def given_command(ctx: click.Context, folder: str = "out") -> str:
    """The command line as given, rebuilt from `ctx` (the options set on the command line or the environment,
    defaults left out) with the value of the option `folder` written DIR and the program named selforacle (the
    console script), whatever ran it: what a results store records of the invocation that made it, without the
    machine's paths."""
    names, level = [], ctx
    while level.parent is not None:  # the subcommands' names; the program's name (any words) is not one
        names.append(level.info_name or "")
        level = level.parent
    words = ["selforacle", *reversed(names)]
    for param in ctx.command.params:
        source = ctx.get_parameter_source(param.name)
        if source not in (click.core.ParameterSource.COMMANDLINE, click.core.ParameterSource.ENVIRONMENT):
            continue
        value, name = ctx.params[param.name], max(param.opts, key=len)
        if getattr(param, "is_flag", False):
            words += [name] if value else []
        elif getattr(param, "multiple", False):  # a repeated option, given once per value
            words += [w for v in value for w in (name, str(v))]
        else:
            words += [name, "DIR" if param.name == folder else str(value)]
    return shlex.join(words)


class Names(click.Choice):
    """A choice among names read when first needed (the monitor registry with its plugins, the tracks, the
    conditions), refused like the library's own checks: the valid names and a 'did you mean'."""

    def __init__(self, names: Callable[[], Sequence[str]], what: str) -> None:
        self._names = names
        self.what = what
        self.case_sensitive = True

    @property
    def choices(self) -> tuple[str, ...]:  # type: ignore[override]
        return tuple(self._names())

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if value in self.choices:
            return value
        self.fail(str(UnknownIdError(self.what, str(value), self.choices)), param, ctx)


def monitor_kinds() -> Names:
    """Monitor kinds: the registry's, plugins included (the registry is the only list)."""

    def names() -> tuple[str, ...]:
        from selforacle.monitors.registry import kinds

        return kinds()

    return Names(names, "monitor kind")


class TrackName(click.ParamType):
    """A track: a named one or a procedural road `road:SEED`, given back in its canonical spelling."""

    name = "track"

    def get_metavar(self, param: click.Parameter, ctx: click.Context | None = None) -> str:
        return "[lake|jungle|mountain|road:SEED]"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        from selforacle.sim.tracks import check_track

        try:
            return check_track(str(value))
        except UnknownIdError as exc:
            self.fail(str(exc), param, ctx)


def tracks() -> TrackName:
    """Track names of the simulator: lake, jungle, mountain or road:SEED."""
    return TrackName()


def conditions() -> Names:
    """Condition names of the simulator: the paper's eight and the stressors."""

    def names() -> tuple[str, ...]:
        from selforacle.sim.conditions import ALL_CONDITIONS

        return tuple(ALL_CONDITIONS)

    return Names(names, "condition")


def runtime_option(flag: str = "--model-runtime", default: str = "torch",
                   what: str = "a driving model's network runs") -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """`FLAG [auto|torch|onnx]`: where networks run (`selforacle.runtimes`); `what` completes "Where ..."."""
    from selforacle.runtimes import RUNTIMES  # no torch import: the CLI starts fast

    return click.option(flag, type=click.Choice(RUNTIMES), default=default, show_default=True,
                        help=f"Where {what}: torch, onnx (onnxruntime on one thread, faster on one core; needs "
                             "selforacle[export]) or auto (onnx when installed).")


#: The healing actions, for the options' choices (the policy's own list is `selforacle.healing.HEALING`).
HEALING_CHOICES = ("none", "slow", "stop", "handover")


def handover_options(fallback_default: str | None, fallback_help: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """`--fallback AGENT` and `--takeover-s S`, the options of healing 'handover' (`selforacle.healing`)."""
    def wrap(func: Callable[..., Any]) -> Callable[..., Any]:
        func = click.option("--takeover-s", type=click.FloatRange(min=0.0), default=1.5, show_default=True,
                            help="handover: seconds the fallback needs to take over; until then the driving "
                                 "model keeps steering under 'slow'")(func)
        return click.option("--fallback", default=fallback_default, show_default=fallback_default is not None,
                            help=fallback_help)(func)
    return wrap


#: `--json` of a command that prints its result: bare, JSON on stdout; `--json FILE` (the old spelling of
#: `evaluate` and `threshold`) writes FILE, deprecated for `--out FILE`.
PRINT = "-"


def json_or_file_option(what: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """`--json [FILE]` for commands whose `--json FILE` wrote a file before `--out` did (kept for one release)."""
    return click.option("--json", "json_arg", is_flag=False, flag_value=PRINT, default=None, metavar="[FILE]",
                        help=f"Print {what} as JSON on stdout (only the JSON goes to stdout). "
                             "--json FILE is the deprecated spelling of --out FILE.")


def json_destination(json_arg: str | None, out: str | None) -> tuple[str | None, str, bool]:
    """(file to write or None, the option naming it, whether to print JSON) from `--json [FILE]` and `--out FILE`.

    `--json FILE` warns once on stderr and counts as `--out FILE`; with `--out` too it is a usage error.
    """
    if json_arg is None or json_arg == PRINT:
        return out, "--out", json_arg == PRINT
    if out is not None:
        raise click.UsageError("give --out FILE (--json FILE is its deprecated spelling), not both")
    logging.getLogger(__name__).warning("--json FILE is deprecated, use --out FILE")
    return json_arg, "--json", False
