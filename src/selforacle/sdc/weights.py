"""Driving-model files: a state dict plus a small metadata dict, saved atomically, loaded with weights_only=True.

File layout (a plain dict, so `torch.load(path, weights_only=True)` reads it without unpickling code)::

    {"format": "selforacle-sdc/1", "model": "dave2", "params": {...}, "preprocessing": {...},
     "training": {...}, "state_dict": {name: tensor}}
"""

from __future__ import annotations

import inspect
import io
import os
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from torch import nn

from selforacle.errors import DataError, UnknownIdError
from selforacle.filecheck import check_int, check_number, check_tensors, fail, meta_state_dict
from selforacle.fileio import atomic_write_bytes, load_tagged
from selforacle.provenance import stamp
from selforacle.sdc.model_input import DrivingPreprocessing
from selforacle.sdc.models import MODELS, build_model

FORMAT = "selforacle-sdc/1"


def save_model(path: str | os.PathLike, name: str, model: nn.Module, *, preprocessing: DrivingPreprocessing,
               training: dict[str, Any] | None = None) -> Path:
    """Write `model` with its metadata to `path` atomically (temporary file, then rename)."""
    payload = {
        "format": FORMAT, "model": name, "params": model.get_params(), "preprocessing": preprocessing.to_dict(),
        "training": training or {},
        "provenance": stamp((training or {}).get("seed")),
        "state_dict": {k: v.detach().cpu().clone() for k, v in model.state_dict().items()},
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    path = Path(path)
    atomic_write_bytes(path, buffer.getvalue())
    return path


#: Model parameters: (type, smallest, largest); sizes bounded so that no file can ask for absurd memory.
PARAM_RANGES: dict[str, tuple[type, float, float]] = {
    "dropout": (float, 0.0, 0.999), "spatial_dropout": (float, 0.0, 0.999), "dense_units": (int, 1, 65_536),
    "hidden": (int, 1, 65_536), "sequence_length": (int, 1, 1000), "pool": (int, 1, 8),
}
#: Fields of the file, their types.
MODEL_FIELDS: dict[str, type] = {"params": dict, "preprocessing": dict, "training": dict, "state_dict": dict}


def check_model_payload(path: str | os.PathLike, payload: dict[str, Any]) -> None:
    """Check every field of a model file, and its tensors against the model its params build (meta device)."""
    if payload.get("model") not in MODELS:
        raise DataError(f"{path}: unknown model {payload.get('model')!r}; known: {', '.join(MODELS)}")
    for name, kind in MODEL_FIELDS.items():
        if not isinstance(payload.get(name), kind):
            raise fail(path, name, "is missing" if name not in payload else f"has type {type(payload[name]).__name__}")
    params = payload["params"]
    known = [p for p in inspect.signature(MODELS[payload["model"]].__init__).parameters if p != "self"]
    for name, value in params.items():
        if name not in known or name not in PARAM_RANGES:
            raise fail(path, f"params.{name}", f"is not a parameter of {payload['model']} ({', '.join(known)})")
        kind, low, high = PARAM_RANGES[name]
        for item in value if name == "pool" and isinstance(value, list | tuple) and len(value) == 2 else [value]:
            if kind is int:
                check_int(path, f"params.{name}", item, int(low), int(high))
            elif not low <= check_number(path, f"params.{name}", item) <= high:
                raise fail(path, f"params.{name}", f"{item} is out of range [{low}, {high}]")
    if "pool" in params and not (isinstance(params["pool"], list | tuple) and len(params["pool"]) == 2):
        raise fail(path, "params.pool", f"must be two integers, got {params['pool']!r:.40}")
    pre = payload["preprocessing"]
    default = DrivingPreprocessing()
    for name in ("crop_top", "crop_bottom"):
        check_int(path, f"preprocessing.{name}", pre.get(name), 0, 10_000)
    for name in ("height", "width"):
        if pre.get(name) != getattr(default, name):
            raise fail(path, f"preprocessing.{name}", f"must be {getattr(default, name)} (the models' input), "
                                                      f"got {pre.get(name)!r:.40}")
    check_tensors(path, "state_dict", payload["state_dict"],
                  meta_state_dict(lambda: build_model(payload["model"], **params)))


def read_model_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read a model file's dict safely (weights_only=True) and check it whole; DataError for a missing, foreign or
    inconsistent file (naming the field)."""
    payload = load_tagged(path, FORMAT, "driving-model")
    check_model_payload(path, payload)
    return payload


def load_model(path: str | os.PathLike) -> tuple[nn.Module, DrivingPreprocessing, dict[str, Any]]:
    """Rebuild the model of a file, in eval mode: returns (model, preprocessing, metadata without weights)."""
    payload = read_model_file(path)
    model = build_model(payload["model"], **payload["params"])
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:
        raise DataError(f"{path}: weights do not fit model {payload['model']!r}: {exc}") from exc
    model.eval()
    meta = {k: v for k, v in payload.items() if k != "state_dict"}
    return model, DrivingPreprocessing.from_dict(payload["preprocessing"]), meta


def default_weights_path(name: str) -> Path:
    """Path of the shipped default weights of model `name` (selforacle/weights/<name>.pt)."""
    if name not in MODELS:
        raise UnknownIdError("agent", name, tuple(MODELS))
    return Path(str(resources.files("selforacle") / "weights" / f"{name}.pt"))
