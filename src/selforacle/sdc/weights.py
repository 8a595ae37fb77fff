"""Driving-model files: a state dict plus a small metadata dict, saved atomically, loaded with weights_only=True.

File layout (a plain dict, so `torch.load(path, weights_only=True)` reads it without unpickling code)::

    {"format": "selforacle-sdc/1", "model": "dave2", "params": {...}, "preprocessing": {...},
     "training": {...}, "state_dict": {name: tensor}}
"""

from __future__ import annotations

import io
import os
from importlib import resources
from pathlib import Path
from typing import Any

import torch
from torch import nn

from selforacle.errors import DataError, UnknownIdError
from selforacle.fileio import atomic_write_bytes, load_tagged
from selforacle.provenance import stamp
from selforacle.sdc.models import MODELS, build_model
from selforacle.sdc.preprocessing import DrivingPreprocessing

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


def read_model_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read a model file's dict safely (weights_only=True); DataError for a missing or foreign file."""
    payload = load_tagged(path, FORMAT, "driving-model")
    if payload.get("model") not in MODELS:
        raise DataError(f"{path}: unknown model {payload.get('model')!r}; known: {', '.join(MODELS)}")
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
