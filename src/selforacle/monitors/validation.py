"""Validation of a loaded monitor file before anything is built from it.

A file that `torch.load(weights_only=True)` accepts can still be inconsistent: a `kind` that does not match
the state, shrunk tensors, missing fields, a NaN gamma shape, or a parameter that would allocate hundreds of
gigabytes (`params.hidden` = 1e6). Every check here runs on the plain values and on networks built on PyTorch's
"meta" device (shapes only, no memory), so a bad file costs nothing and fails with DataError naming the file
and the field.
"""

from __future__ import annotations

import inspect
import os
from collections.abc import Mapping
from typing import Any

from selforacle.errors import DataError, SelfOracleError
from selforacle.filecheck import FileContentError
from selforacle.filecheck import check_int as _check_int
from selforacle.filecheck import check_number as _check_number
from selforacle.filecheck import fail as _fail

#: Appended to every refusal of a monitor file: a file of an older SelfOracle is refused, not half-loaded.
RETRAIN = ("if it was made by an older SelfOracle, train it again with "
           "`selforacle monitor train --kind KIND --data DIR --out FILE`")

#: Required top-level fields and their types.
FIELDS: dict[str, type | tuple[type, ...]] = {
    "kind": str, "params": dict, "preprocessing": dict, "gamma": dict, "thresholds": (list, tuple),
    "filter_k": int, "training": dict, "state": dict,
}
#: Integer parameters: (smallest, largest) allowed. Sizes are bounded so no file can ask for absurd memory.
INT_RANGES: dict[str, tuple[int, int]] = {
    "epochs": (1, 1_000_000), "batch_size": (1, 1_000_000), "samples_per_epoch": (1, 10**12),
    "filter_k": (1, 10_000), "crop_top": (0, 10_000), "crop_bottom": (0, 10_000), "height": (1, 2048),
    "width": (1, 2048), "hidden": (1, 65_536), "channels": (1, 4096), "code": (1, 65_536), "latent": (1, 65_536),
    "sequence_length": (1, 1000), "pca_frames": (1, 10**9), "k_neighbours": (1, 10**9), "score_stride": (1, 10**6),
    "pca_batch": (1, 10**6), "calibration_blocks": (1, 10**6), "seed": (-(2**63), 2**64 - 1),
}
#: Integer parameters that may be None (then the kind's default rule applies).
OPTIONAL = {"samples_per_epoch", "filter_k", "k_neighbours"}
#: Float parameters: (smallest, largest, smallest excluded).
FLOAT_RANGES: dict[str, tuple[float, float, bool]] = {
    "calibration_split": (0.0, 0.999999, False), "learning_rate": (0.0, 1e3, True), "beta": (0.0, 1e6, False),
}
#: Largest stored filter k (the base clips its own choice to 12; a user may ask for more).
MAX_FILTER_K = INT_RANGES["filter_k"][1]


#: A parameter's type, named as a message says it, by the type of the constructor's default.
TYPE_NAMES: tuple[tuple[type, tuple[type, ...], str], ...] = (
    (bool, (bool,), "true or false"), (int, (int,), "an integer"), (float, (int, float), "a number"),
    (str, (str,), "a string"), (list, (list, tuple), "a list"), (tuple, (list, tuple), "a list"),
    (dict, (dict,), "a dict"),
)


def param_defaults(cls: type) -> dict[str, Any]:
    """Each keyword parameter of the kind's constructors (most derived first) and its default."""
    defaults: dict[str, Any] = {}
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None or klass is object:
            continue
        for p in inspect.signature(init).parameters.values():
            if p.kind == p.KEYWORD_ONLY and p.name not in defaults:
                defaults[p.name] = None if p.default is p.empty else p.default
    return defaults


def check_param_type(path: str | os.PathLike, cls: type, name: str, value: Any, default: Any) -> None:
    """A parameter of the type of its default (a list where the kind takes a list, an integer where an integer):
    a file whose kind does not match its parameters fails here, naming the parameter."""
    if default is None or (value is None and name in OPTIONAL):
        return
    for of, accepted, words in TYPE_NAMES:
        if isinstance(default, of):
            if isinstance(value, bool) != (of is bool) or not isinstance(value, accepted):
                raise _fail(path, f"params.{name}", f"must be {words} for kind {cls.kind!r}, got "
                                                    f"{type(value).__name__} {value!r:.40}")
            return


def check_params(path: str | os.PathLike, cls: type, params: Mapping[str, Any]) -> None:
    """Parameters known to the kind's constructor, each of the right type and in range."""
    defaults = param_defaults(cls)
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise _fail(path, "params", f"unknown parameter(s) {', '.join(map(str, unknown))} for kind {cls.kind!r}")
    for name, value in params.items():
        field = f"params.{name}"
        check_param_type(path, cls, name, value, defaults[name])
        if name in INT_RANGES:
            if value is None and name in OPTIONAL:
                continue
            items = value if isinstance(value, list | tuple) and name in ("hidden", "channels") else [value]
            if not items:
                raise _fail(path, field, "is empty")
            for item in items:
                _check_int(path, field, item, *INT_RANGES[name])
        elif name in FLOAT_RANGES:
            low, high, open_low = FLOAT_RANGES[name]
            number = _check_number(path, field, value)
            if number < low or number > high or (open_low and number == low):
                raise _fail(path, field, f"{number} is out of range {'(' if open_low else '['}{low}, {high}]")


def check_gamma(path: str | os.PathLike, gamma: Mapping[str, Any]) -> None:
    """Finite gamma parameters with a positive shape and scale (a NaN shape would never alarm)."""
    for name in ("shape", "scale", "n", "ks_statistic", "ks_pvalue"):
        if name not in gamma:
            raise _fail(path, f"gamma.{name}", "is missing")
    for name in ("shape", "scale"):
        if _check_number(path, f"gamma.{name}", gamma[name]) <= 0:
            raise _fail(path, f"gamma.{name}", f"must be positive, got {gamma[name]}")
    _check_int(path, "gamma.n", gamma["n"], 0, 2**63)
    for name in ("ks_statistic", "ks_pvalue"):
        value = gamma[name]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _fail(path, f"gamma.{name}", f"must be a number, got {value!r:.40}")


def check_thresholds(path: str | os.PathLike, thresholds: Any) -> None:
    for i, pair in enumerate(thresholds):
        if not isinstance(pair, list | tuple) or len(pair) != 2:
            raise _fail(path, f"thresholds[{i}]", "must be a pair [epsilon, theta]")
        eps = _check_number(path, f"thresholds[{i}]", pair[0])
        _check_number(path, f"thresholds[{i}]", pair[1])
        if not 0 < eps < 1:
            raise _fail(path, f"thresholds[{i}]", f"epsilon {eps} is not in (0, 1)")


def validate_payload(path: str | os.PathLike, payload: Mapping[str, Any]) -> Any:
    """Check a whole monitor file payload; return an unfitted monitor of its kind with its parameters.

    Raises FileContentError (exit status 2 in the CLI) naming the file and the first bad field, and how to retrain.
    """
    try:
        return _checked_monitor(path, payload)
    except FileContentError as exc:
        raise FileContentError(f"{exc}; {RETRAIN}") from None


def _checked_monitor(path: str | os.PathLike, payload: Mapping[str, Any]) -> Any:
    from selforacle.monitors.registry import spec

    for name, kind in FIELDS.items():
        if name not in payload:
            raise _fail(path, name, "is missing")
        if not isinstance(payload[name], kind) or isinstance(payload[name], bool):
            raise _fail(path, name, f"has type {type(payload[name]).__name__}")
    try:
        cls = spec(payload["kind"]).load()
    except SelfOracleError as exc:
        raise _fail(path, "kind", str(exc)) from None
    check_params(path, cls, payload["params"])
    _check_int(path, "filter_k", payload["filter_k"], 1, MAX_FILTER_K)
    check_gamma(path, payload["gamma"])
    check_thresholds(path, payload["thresholds"])
    try:
        monitor = cls(**payload["params"])
        monitor._check_params()
    except (TypeError, ValueError, SelfOracleError) as exc:
        raise _fail(path, "params", str(exc).splitlines()[0]) from None
    if payload["preprocessing"] != monitor.preprocessing.to_dict():
        raise _fail(path, "preprocessing", f"{payload['preprocessing']} does not match the parameters "
                                           f"({monitor.preprocessing.to_dict()})")
    try:
        monitor._check_state(path, payload["state"])
    except (TypeError, ValueError, AttributeError, KeyError, IndexError, RuntimeError) as exc:
        if isinstance(exc, DataError):
            raise
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise _fail(path, "kind", f"the parameters do not build a {payload['kind']!r} monitor ({first})") from None
    return monitor
