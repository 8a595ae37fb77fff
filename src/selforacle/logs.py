"""The `selforacle` logger: one stderr handler for the CLI (`-v` DEBUG, default INFO, `-q` WARNING) and the switch
of the progress bars.

Library modules log with `logging.getLogger(__name__)` (all under `selforacle.`) and never print. Without the CLI
nothing is configured here, so an application that uses the package decides where its records go (by Python's
default, warnings reach stderr and info lines nowhere).
"""

from __future__ import annotations

import logging

import click

LOGGER_NAME = "selforacle"
#: The CLI's levels: -q, default, -v.
QUIET, DEFAULT, VERBOSE = logging.WARNING, logging.INFO, logging.DEBUG


class EchoHandler(logging.Handler):
    """Writes each record as one line to whatever stderr is at the time (click's test runner swaps it per call).

    Info lines are the message alone, as the commands' notes were before; warnings and errors say so first.
    """

    def __init__(self, timestamps: bool = False) -> None:
        super().__init__()
        fmt = "%(asctime)s %(levelname)s %(name)s: %(message)s" if timestamps else "%(message)s"
        self.setFormatter(logging.Formatter(fmt))
        self.timestamps = timestamps

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
            if record.levelno >= logging.WARNING and not self.timestamps:
                text = f"{record.levelname.lower()}: {text}"
            click.echo(text, err=True)
        except Exception:  # a logging call never fails its caller
            self.handleError(record)


def configure(level: int = DEFAULT, *, timestamps: bool = False) -> logging.Logger:
    """Point the `selforacle` logger at stderr with `level` (replacing an earlier CLI handler); returns it."""
    logger = logging.getLogger(LOGGER_NAME)
    for handler in [h for h in logger.handlers if isinstance(h, EchoHandler)]:
        logger.removeHandler(handler)
    logger.addHandler(EchoHandler(timestamps))
    logger.setLevel(level)
    return logger


def verbosity(verbose: int, quiet: int) -> int:
    """The level of the CLI's -v/-q counts: -q WARNING, -qq ERROR, default INFO, -v DEBUG."""
    if verbose and quiet:
        raise click.UsageError("give --verbose or --quiet, not both")
    if quiet:
        return QUIET if quiet == 1 else logging.ERROR
    return VERBOSE if verbose else DEFAULT


def show_progress() -> bool:
    """Whether progress bars are drawn: yes unless the `selforacle` logger was set above INFO (`-q`).

    An unset level (the package used as a library) keeps the bars.
    """
    level = logging.getLogger(LOGGER_NAME).level
    return level == logging.NOTSET or level <= logging.INFO
