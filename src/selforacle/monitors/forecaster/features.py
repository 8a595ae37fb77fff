"""What the forecaster sees of a frame, and how its recent history becomes features (shared by training, batch
scoring and the online stream, so that all three compute the same numbers the same way).

Per frame t the car knows its camera frame, its speed at t and the commands it gave up to t-1 (steering, throttle,
brake: the recording's row t holds the command given *after* frame t, so the commands enter lagged by one frame),
and, optionally, other monitors' values at t. These form the frame's *base* row; `History` turns the base rows of
a run into features: each base value, its fast and slow exponential means, their difference (its recent rise) and
its slow standard deviation, and its deviation from the run's own start (the fast mean minus the mean of the
run's first `BASELINE` values: what changed since this drive began, whatever the track looks like). The update is one recursion run frame by frame in batch and online alike, so online
scores equal offline ones exactly.

Optionally (source `route`) the car also knows its route: the map of the road it drives, as a navigation system
has it (`route`: `Odometer` places the car on the route by integrating its own speed from the
route's start, and `Route` reads the road's curvature at points ahead of it, `ROUTE_AHEAD_M`). The camera does
not show the road 45-70 m ahead, where the curve lies that a misbehaviour 4-7 s later happens in; the map does.

The simulator's privileged columns (the injected condition, its intensity and daylight, the cross-track error,
the misbehaviour labels and the pose) describe the truth: `check_inputs` refuses them as inputs. The route's
position comes from the speed, never from the recorded pose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from selforacle.data.preprocessing import check_camera_frame
from selforacle.data.recordings import as_recorded, command_as_logged
from selforacle.errors import DataError
from selforacle.filters import stream_bounds

#: Columns of a recording that encode the injected condition or the truth: labels and references, never inputs.
PRIVILEGED: frozenset[str] = frozenset({
    "condition", "intensity", "daylight", "cte", "misbehaviour", "crashed", "obe", "rate", "progress", "x", "y",
    "s", "heading_error", "lap", "track", "direction", "time_s", "frame", "loss", "score", "alarm", "healing",
})
#: Telemetry the car knows: the commands lagged by one frame, the speed as measured at the frame.
COMMANDS: tuple[str, ...] = ("steering", "throttle", "brake")
TELEMETRY_NAMES: tuple[str, ...] = ("steering", "throttle", "brake", "speed", "abs_steering", "steering_change",
                                    "speed_change")
IMAGE_NAMES: tuple[str, ...] = (
    "red", "green", "blue", "gray_top", "gray_bottom", "contrast", "saturation", "grad_h", "grad_v",
    "band_0", "band_1", "band_2", "band_3", "lr_bottom", "edge_left", "edge_right", "grad_ratio",
)
#: Rates of the fast and slow exponential means (about 6 and 48 frames: half a second and four at 12 fps).
FAST, SLOW = 1.0 / 6.0, 1.0 / 48.0
#: Frames over which a run's own baseline is averaged (its first 10 s at 12 fps); "dev" is the fast mean minus it.
BASELINE = 120
STATS: tuple[str, ...] = ("now", "fast", "slow", "rise", "std", "dev")
SOURCES: tuple[str, ...] = ("image", "telemetry", "route", "scores")
#: Metres ahead of the car at which the route's curvature is read, and the stretch [m] averaged around each.
ROUTE_AHEAD_M: tuple[int, ...] = (0, 20, 40, 60, 80)
ROUTE_SMOOTH_M = 10.0
ROUTE_NAMES: tuple[str, ...] = tuple(f"curvature_{a}m" for a in ROUTE_AHEAD_M)


def check_inputs(inputs: Sequence[str]) -> tuple[str, ...]:
    """The monitor names given as extra inputs, checked: a privileged column is refused with a clear error."""
    names = tuple(str(n).strip() for n in inputs if str(n).strip())
    bad = [n for n in names if n.lower() in PRIVILEGED]
    if bad:
        raise DataError(f"{', '.join(bad)}: privileged simulator column(s) (the injected condition or the truth) "
                        "cannot be forecaster inputs; give monitor kinds, e.g. sae,lstm-trend,mcdropout")
    if len(set(names)) != len(names):
        raise DataError(f"inputs named twice: {', '.join(names)}")
    return names


def image_stats(frame: np.ndarray) -> np.ndarray:
    """17 cheap statistics of one raw RGB uint8 camera frame (H, W, 3): colour, brightness by band and half,
    contrast, saturation and gradient energy (overall, by side), from a 4x4 block-mean thumbnail."""
    f = check_camera_frame(frame)  # DataError for a float, grey or empty frame
    h, w = (f.shape[0] // 4) * 4, (f.shape[1] // 4) * 4
    small = f[:h, :w].astype(np.float32).reshape(h // 4, 4, w // 4, 4, 3).mean(axis=(1, 3)) / 255.0
    gray = small.mean(axis=2)
    rgb = small.reshape(-1, 3).mean(axis=0)
    half = gray.shape[0] // 2
    gh = np.abs(np.diff(gray, axis=1))
    gv = np.abs(np.diff(gray, axis=0))
    bands = [float(b.mean()) for b in np.array_split(gray, 4, axis=0)]
    bottom = gray[half:]
    mid = bottom.shape[1] // 2
    gh_bottom = gh[half:]
    edge_left, edge_right = float(gh_bottom[:, :mid].mean()), float(gh_bottom[:, mid:].mean())
    grad_h, grad_v = float(gh.mean()), float(gv.mean())
    values = [float(rgb[0]), float(rgb[1]), float(rgb[2]), float(gray[:half].mean()), float(bottom.mean()),
              float(gray.std()), float((small.max(axis=2) - small.min(axis=2)).mean()), grad_h, grad_v, *bands,
              float(bottom[:, :mid].mean() - bottom[:, mid:].mean()), edge_left, edge_right,
              grad_h / (grad_v + 1e-3)]
    return np.asarray(values, dtype=np.float64)


def telemetry_rows(log: pd.DataFrame, streams: np.ndarray | None = None) -> np.ndarray:
    """(n, 7) telemetry base rows of one run's log: the commands of the frame before (0 at the first frame), the
    speed at the frame, |steering|, the change of steering and of speed from the frame before. With `streams`
    (`selforacle.restarts.restart_segments`), each stream begins as a run does (what `TelemetryState` gives
    online after a restart)."""
    for col in (*COMMANDS, "speed"):
        if col not in log.columns:
            raise DataError(f"the recording has no {col!r} column (the forecaster reads steering, throttle, brake, "
                            "speed)")
    if streams is not None and len(log):
        return np.concatenate([telemetry_rows(log.iloc[a:b]) for a, b in stream_bounds(streams)])
    n = len(log)
    cmd = np.zeros((n, len(COMMANDS)))
    if n > 1:
        cmd[1:] = log[list(COMMANDS)].to_numpy(dtype=np.float64)[:-1]
    speed = log["speed"].to_numpy(dtype=np.float64)
    prev_steer = np.concatenate([[0.0], cmd[:-1, 0]]) if n else np.zeros(0)
    prev_speed = np.concatenate([speed[:1], speed[:-1]]) if n else np.zeros(0)
    return np.column_stack([cmd, speed, np.abs(cmd[:, 0]), cmd[:, 0] - prev_steer, speed - prev_speed])


class TelemetryState:
    """Online `telemetry_rows`: one row per frame from the last command and the speed now."""

    def __init__(self) -> None:
        self.prev_steer = 0.0
        self.prev_speed: float | None = None

    def push(self, telemetry: Mapping[str, float]) -> np.ndarray:
        """`telemetry`: 'speed' at this frame and 'steering', 'throttle', 'brake' of the command before it (0 at the
        first frame of a run). Each value is taken as a recording stores it (`command_as_logged`, `as_recorded`),
        so that the row equals the one `telemetry_rows` reads back from the recording."""
        try:
            logged = command_as_logged(*(float(telemetry.get(c, 0.0)) for c in COMMANDS))
            cmd = [as_recorded(logged[c]) for c in COMMANDS]
            speed = as_recorded(float(telemetry["speed"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"forecaster telemetry needs a numeric 'speed' (and the last command): {exc}") from None
        prev_speed = speed if self.prev_speed is None else self.prev_speed
        row = np.array([*cmd, speed, abs(cmd[0]), cmd[0] - self.prev_steer, speed - prev_speed])
        self.prev_steer, self.prev_speed = cmd[0], speed
        return row


class History:
    """Per base value: now, fast and slow exponential means, rise (fast - slow), slow standard deviation and the
    deviation of the fast mean from the run's baseline (the mean of its first `BASELINE` finite values).

    A NaN base value (an input monitor not yet scoring) leaves the means as they were; they start at the first
    finite value. `push` (online) and `run` (a whole run) apply the same recursion.
    """

    def __init__(self, width: int) -> None:
        self.fast = np.full(width, np.nan)
        self.slow = np.full(width, np.nan)
        self.slow_sq = np.full(width, np.nan)
        self.base = np.full(width, np.nan)
        self.count = np.zeros(width)

    def push(self, row: np.ndarray) -> np.ndarray:
        x = np.asarray(row, dtype=np.float64)
        ok = np.isfinite(x)
        fresh = ok & np.isnan(self.fast)
        upd = ok & ~fresh
        xs = np.where(ok, x, 0.0)
        self.fast = np.where(fresh, xs, np.where(upd, self.fast + FAST * (xs - self.fast), self.fast))
        self.slow = np.where(fresh, xs, np.where(upd, self.slow + SLOW * (xs - self.slow), self.slow))
        self.slow_sq = np.where(fresh, xs * xs, np.where(upd, self.slow_sq + SLOW * (xs * xs - self.slow_sq),
                                                           self.slow_sq))
        grow = ok & (self.count < BASELINE)
        self.count = np.where(grow, self.count + 1, self.count)
        self.base = np.where(fresh, xs, np.where(grow & ~fresh, self.base + (xs - self.base) / np.maximum(self.count, 1),
                                                 self.base))
        std = np.sqrt(np.maximum(self.slow_sq - self.slow * self.slow, 0.0))
        return np.concatenate([np.where(ok, x, np.nan), self.fast, self.slow, self.fast - self.slow, std,
                               self.fast - self.base])

    @classmethod
    def run(cls, base: np.ndarray, streams: np.ndarray | None = None) -> np.ndarray:
        """Features of every frame of one run from its (n, d) base rows, the history begun again at each new
        stream (`selforacle.restarts.restart_segments`; None: one stream)."""
        base = np.asarray(base, dtype=np.float64)
        out = np.empty((len(base), base.shape[1] * len(STATS)))
        for a, b in stream_bounds(np.zeros(len(base)) if streams is None else streams):
            state = cls(base.shape[1])
            for t in range(a, b):
                out[t] = state.push(base[t])
        return out


def feature_names(base_names: Sequence[str]) -> list[str]:
    """Names of `History` features, in order: '<stat>:<base>'."""
    return [f"{stat}:{name}" for stat in STATS for name in base_names]


def base_names(inputs: Sequence[str], route: bool = False) -> list[str]:
    """Base-row names: the image statistics, the telemetry, the route's (with `route`), then one per input
    monitor."""
    return [*(f"image.{n}" for n in IMAGE_NAMES), *(f"telemetry.{n}" for n in TELEMETRY_NAMES),
            *(f"route.{n}" for n in ROUTE_NAMES if route), *(f"scores.{n}" for n in inputs)]


def source_columns(names: Sequence[str], sources: Sequence[str]) -> np.ndarray:
    """Indices of the features (`feature_names`) whose base value belongs to one of `sources`."""
    unknown = set(sources) - set(SOURCES)
    if unknown:
        raise DataError(f"unknown feature source(s) {', '.join(sorted(unknown))}; choose from {', '.join(SOURCES)}")
    return np.asarray([i for i, n in enumerate(names) if n.split(":", 1)[1].split(".", 1)[0] in sources],
                      dtype=np.int64)
