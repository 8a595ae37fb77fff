"""Exceptions of SelfOracle. Messages name the value, what was allowed and, where possible, a fix."""

from __future__ import annotations

import difflib


class SelfOracleError(Exception):
    """Base class: every error the CLI turns into one line and exit status 2."""


class DataError(SelfOracleError, ValueError):
    """Bad input data: a missing folder, an unreadable image, a malformed CSV."""


class NotFittedError(SelfOracleError, RuntimeError):
    """A monitor was used before `fit` (or `load`)."""


class ThresholdNotInferredError(SelfOracleError, RuntimeError):
    """A threshold was requested before the gamma distribution was fitted."""


class UnknownIdError(SelfOracleError, KeyError):
    """An unknown name (monitor kind, track, condition, agent) with the valid ones and a 'did you mean'."""

    def __init__(self, what: str, value: str, valid: list[str] | tuple[str, ...]) -> None:
        hint = difflib.get_close_matches(value, list(valid), n=1)
        message = f"unknown {what} {value!r}; valid: {', '.join(valid)}"
        if hint:
            message += f" (did you mean {hint[0]!r}?)"
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


class TrackNameError(UnknownIdError):
    """A track name that is neither a named track nor `road:SEED`; the message names the valid forms."""

    def __init__(self, value: str, named: tuple[str, ...], forms: str, reason: str = "") -> None:
        super().__init__("track", value, named)
        hint = self.message.partition(" (did you mean")[2]
        self.message = (f"unknown track {value!r}" + (f" ({reason})" if reason else "")
                        + f"; valid: {forms}" + (f" (did you mean{hint}" if hint else ""))
