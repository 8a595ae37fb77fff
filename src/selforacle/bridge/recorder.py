"""Recordings of bridged drives: frames and `driving_log.csv` in the simulator issue's format (thin layer).

The Udacity simulator reports misbehaviours through its own fields: `crash` while the car is crashed, and the
counters `tot_obes` / `tot_crashes`. A frame is a misbehaviour frame when `crash` is set or a counter has risen
since the previous frame (`MisbehaviourTracker`).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any

from selforacle.bridge.protocol import Telemetry
from selforacle.data.recordings import MONITOR_COLUMNS, SIM_COLUMNS, RecordingWriter, command_as_logged
from selforacle.oracle import OracleStep

#: Columns the bridge adds after `SIM_COLUMNS` (+ `MONITOR_COLUMNS`): the simulator's counters and what the bridge sent.
BRIDGE_COLUMNS: tuple[str, ...] = ("tot_obes", "tot_crashes", "waypoint", "confidence")


class MisbehaviourTracker:
    """Turn the simulator's `crash`, `tot_obes` and `tot_crashes` fields into per-frame (crashed, obe) flags."""

    def __init__(self) -> None:
        self.obes: float | None = None
        self.crashes: float | None = None

    def reset(self) -> None:
        """Forget the counters (a new connection may restart them)."""
        self.obes = self.crashes = None

    def update(self, extra: dict[str, Any]) -> tuple[int, int]:
        """(crashed, obe) for one frame: crashed if `crash` is set or `tot_crashes` rose, obe if `tot_obes` rose."""
        obes, crashes = extra.get("tot_obes"), extra.get("tot_crashes")
        obe = int(obes is not None and self.obes is not None and obes > self.obes)
        crashed = int(bool(extra.get("crash", 0)) or (crashes is not None and self.crashes is not None
                                                      and crashes > self.crashes))
        if obes is not None:
            self.obes = obes
        if crashes is not None:
            self.crashes = crashes
        return crashed, obe


def _cell(value: Any) -> object:
    if value is None:
        return ""
    if isinstance(value, float):
        return value if math.isfinite(value) else ""
    return value


class BridgeRecorder:
    """One row per served frame: the frame, the command sent, the simulator's fields and the oracle's output."""

    def __init__(self, out_dir: str | os.PathLike, *, monitor: bool = False) -> None:
        columns = SIM_COLUMNS + (MONITOR_COLUMNS if monitor else ()) + BRIDGE_COLUMNS
        self.monitor = monitor
        self.writer = RecordingWriter(out_dir, columns)
        self.root = self.writer.root
        self.tracker = MisbehaviourTracker()
        self._t0: float | None = None
        self.misbehaviour_frames = 0

    @property
    def count(self) -> int:
        return self.writer.count

    def write(self, telemetry: Telemetry, steering: float, throttle: float, brake: float, confidence: int,
              oracle_step: OracleStep | None = None) -> None:
        """Append one frame (throttle >= 0 and brake >= 0 as Udacity writes them)."""
        extra = telemetry.extra
        if self._t0 is None:
            self._t0 = time.monotonic()
        crashed, obe = self.tracker.update(extra)
        self.misbehaviour_frames += int(crashed or obe)
        fields: dict[str, object] = {
            **command_as_logged(steering, throttle, brake), "speed": float(telemetry.speed), "frame": self.writer.count,
            "time_s": round(float(extra.get("time_s", time.monotonic() - self._t0)), 4),
            "lap": int(extra["lap"]) if "lap" in extra else "",
            "crashed": crashed, "obe": obe, "misbehaviour": int(crashed or obe),
            "confidence": int(confidence),
        }
        for key in ("track", "direction", "condition", "intensity", "daylight", "cte", "tot_obes", "tot_crashes",
                    "waypoint"):
            value = extra.get(key)
            fields[key] = _cell(int(value) if key in ("tot_obes", "tot_crashes", "waypoint")
                                and value is not None else value)
        if self.monitor:
            loss = getattr(oracle_step, "loss", None)
            score = getattr(oracle_step, "score", None)
            fields["loss"] = _cell(None if loss is None else float(loss))
            fields["score"] = _cell(None if score is None else float(score))
            fields["alarm"] = int(bool(getattr(oracle_step, "alarm", False)))
            fields["healing"] = int(bool(getattr(oracle_step, "healing", False)))  # in an alarm episode
        self.writer.write(telemetry.image, **fields)

    def close(self) -> None:
        self.writer.close()

    def __enter__(self) -> BridgeRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
