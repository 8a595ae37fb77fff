"""Monitors: reconstructors (SAE, DAE, CAE, VAE, LSTM) and DeepRoad behind one interface (`base.Monitor`)."""

from __future__ import annotations

import logging
import os

from selforacle.monitors.registry import display_name_of, kinds, make, register, spec, study_kinds


def load_monitor(path: str | os.PathLike):
    """Load a fitted monitor from its file (safely: no code in the file can run)."""
    from selforacle.monitors.base import read_monitor_file
    from selforacle.monitors.validation import validate_payload

    payload = read_monitor_file(path)
    validate_payload(path, payload)
    monitor = spec(payload["kind"]).load().from_payload(payload)
    logging.getLogger(__name__).debug("loaded %s: a %s monitor (format version %s)", path, payload["kind"],
                                      payload.get("format_version"))
    return monitor


__all__ = ["display_name_of", "kinds", "load_monitor", "make", "register", "spec", "study_kinds"]
