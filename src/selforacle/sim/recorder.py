"""Write simulator runs as Udacity-format recordings (thin layer on `selforacle.data.recordings`)."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from selforacle.alarms import OracleStep
from selforacle.data.recordings import MONITOR_COLUMNS, SIM_COLUMNS, RecordingWriter, command_as_logged

#: Recording column of the frames the fallback driver drove (healing 'handover').
FALLBACK_COLUMN = "fallback"


class SimRecorder:
    """One row per frame: images of the rendered cameras, the command, and the simulator's own columns.

    `monitor` adds the oracle's columns, `fallback` a column `fallback` (1 on the frames the fallback driver drove,
    healing 'handover'); `images` False writes the driving log only (a closed-loop run needs no images).
    """

    def __init__(self, out_dir: str | os.PathLike, *, monitor: bool = False, fallback: bool = False,
                 images: bool = True) -> None:
        columns = SIM_COLUMNS + (MONITOR_COLUMNS if monitor else ()) + ((FALLBACK_COLUMN,) if fallback else ())
        self.monitor = monitor
        self.fallback = fallback
        self.images = images
        self.writer = RecordingWriter(out_dir, columns)
        self.root = self.writer.root

    def write(self, frames: dict[str, np.ndarray], telemetry: dict[str, Any], steering: float, throttle: float,
              brake: float, oracle_step: OracleStep | None = None, *, fallback: bool = False) -> None:
        """Append the frame's images and row (throttle >= 0 and brake >= 0, as Udacity writes them)."""
        fields: dict[str, object] = {
            **command_as_logged(steering, throttle, brake), "speed": float(telemetry["speed"]),
        }
        for key in SIM_COLUMNS:
            fields[key] = telemetry[key]
        fields["time_s"] = round(float(telemetry["time_s"]), 4)
        if self.monitor:
            loss = getattr(oracle_step, "loss", None)
            score = getattr(oracle_step, "score", None)
            fields["loss"] = "" if loss is None or loss != loss else float(loss)
            fields["score"] = "" if score is None else float(score)
            fields["alarm"] = int(bool(getattr(oracle_step, "alarm", False)))
            fields["healing"] = int(bool(getattr(oracle_step, "healing", False)))  # in an alarm episode
        if self.fallback:
            fields[FALLBACK_COLUMN] = int(bool(fallback))
        if not self.images:
            self.writer.write(None, **fields)  # type: ignore[arg-type]
            return
        center = frames.get("center")
        if center is None:
            raise ValueError("a recording needs the centre camera")
        self.writer.write(center, frames.get("left"), frames.get("right"), **fields)

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> SimRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
