"""Click command groups, one module per pipeline stage; `selforacle.cli` loads them lazily."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any

import click

from selforacle.errors import SelfOracleError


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
