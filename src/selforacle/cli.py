"""Command-line interface: the root `selforacle` group.

Thin by design: each command group lives in `selforacle.commands.<area>` (argument parsing only) and is imported
lazily, so `selforacle --help` does not pay for importing PyTorch or Panda3D.
"""

from __future__ import annotations

import importlib
import importlib.util

import click

#: command name -> "module:attribute" of a click command or group
COMMANDS: dict[str, str] = {
    "monitor": "selforacle.commands.monitor:monitor",
    "threshold": "selforacle.commands.monitor:threshold",
    "sim": "selforacle.commands.sim:sim",
    "sdc": "selforacle.commands.sdc:sdc",
    "evaluate": "selforacle.commands.evaluation:evaluate",
    "study": "selforacle.commands.evaluation:study",
    "report": "selforacle.commands.report:report",
    "demo": "selforacle.commands.demo:demo",
    "drive": "selforacle.commands.bridge:drive",
}


class LazyGroup(click.Group):
    """A click group whose subcommands are imported on first use."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        names = set(super().list_commands(ctx))
        for name, target in COMMANDS.items():
            module = target.split(":")[0]
            if importlib.util.find_spec(module) is not None:
                names.add(name)
        return sorted(names)

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in self.commands:
            return self.commands[cmd_name]
        target = COMMANDS.get(cmd_name)
        if target is None:
            return None
        module_name, attr = target.split(":")
        if importlib.util.find_spec(module_name) is None:
            return None
        return getattr(importlib.import_module(module_name), attr)


@click.group(cls=LazyGroup)
@click.version_option(package_name="selforacle")
@click.option("--verbose", "-v", count=True, help="Also log debug lines on stderr (files written, models loaded).")
@click.option("--quiet", "-q", count=True,
              help="Log only warnings on stderr and draw no progress bars (-qq: errors only).")
def main(verbose: int, quiet: int) -> None:
    """SelfOracle: predict misbehaviours of DNN-driven cars before they happen.

    Results go to stdout (with --json as one JSON document); notes, warnings and progress bars go to stderr.
    """
    from selforacle.logs import configure, verbosity

    configure(verbosity(verbose, quiet))


if __name__ == "__main__":
    main()
