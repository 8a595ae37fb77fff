"""Checks of a loaded model or monitor file's values, before anything is built from them.

Messages name the file and the field (e.g. ``params.hidden``, ``state.net.0.weight``); the CLI turns the error into
one line and exit status 2. Networks are compared on PyTorch's "meta" device: shapes only, no memory.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from typing import Any

import torch

from selforacle.errors import DataError


class FileContentError(DataError):
    """A model or monitor file whose content is inconsistent; the message names the file and the field."""


def fail(path: str | os.PathLike, field: str, why: str) -> FileContentError:
    return FileContentError(f"{path}: field {field!r}: {why}")


def check_int(path: str | os.PathLike, field: str, value: Any, low: int, high: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise fail(path, field, f"must be an integer, got {type(value).__name__} {value!r:.40}")
    if not low <= value <= high:
        raise fail(path, field, f"{value} is out of range [{low}, {high}]")


def check_number(path: str | os.PathLike, field: str, value: Any) -> float:
    try:
        number = float(value) if isinstance(value, int | float) and not isinstance(value, bool) else math.nan
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise fail(path, field, f"must be a finite number, got {value!r:.40}")
    return number


def check_tensors(path: str | os.PathLike, field: str, stored: Any, expected: Mapping[str, torch.Tensor],
                  what: str = "network") -> None:
    """`stored` must hold exactly the tensors of `expected` (e.g. a meta-device state dict), shape for shape."""
    if not isinstance(stored, Mapping):
        raise fail(path, field, f"must be a dict of tensors, got {type(stored).__name__}")
    missing = [k for k in expected if k not in stored]
    extra = [k for k in stored if k not in expected]
    if missing or extra:
        problem = (f"missing {', '.join(missing[:3])}" if missing else "") + (" and " if missing and extra else "") + (
            f"unexpected {', '.join(map(str, extra[:3]))}" if extra else "")
        raise fail(path, field, f"does not match the {what} of these parameters: {problem}")
    for key, want in expected.items():
        got = stored[key]
        if not isinstance(got, torch.Tensor):
            raise fail(path, f"{field}.{key}", f"must be a tensor, got {type(got).__name__}")
        if tuple(got.shape) != tuple(want.shape):
            raise fail(path, f"{field}.{key}", f"has shape {tuple(got.shape)}, the parameters give "
                                                f"{tuple(want.shape)}")
        if got.is_floating_point() and not bool(torch.isfinite(got).all()):
            raise fail(path, f"{field}.{key}", "holds NaN or infinite values")


def meta_state_dict(module_factory: Any) -> dict[str, torch.Tensor]:
    """The state dict (shapes only) of the module `module_factory()` builds, on the meta device: no memory used."""
    with torch.device("meta"):
        return module_factory().state_dict()


