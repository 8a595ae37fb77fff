"""`check_monitor`: one suite of checks that every monitor kind passes (in the manner of scikit-learn's
`check_estimator` / `parametrize_with_checks`), for SelfOracle's kinds, the study's kinds and a plugin's.

    from selforacle.monitor_checks import check_monitor, write_check_recording

    recording = write_check_recording(tmp / "run")          # 96 frames, two restarts
    report = check_monitor(build, recording, tmp_dir=tmp)   # build: () -> a fitted monitor

The checks, in order (`CHECKS`); the first failure raises `CheckFailed` (an AssertionError) naming the kind, the
check and what differed:

- ``score``: the recording scored offline (`selforacle.monitors.pipeline.score_recording`, the path of
  `selforacle monitor score`) gives one loss per frame, finite where scored (NaN where not, never inf), some
  frames scored; the thresholds are finite and `filter_k_` is a positive integer.
- ``stream``: the online oracle (`selforacle.oracle.OnlineOracle`) stepped over the recording's decoded frames,
  reset at each restart frame (`selforacle.restarts.restart_segments`) as the controller does, and given the
  telemetry when it reads it (speed now, the last command of the frame before, zeros after a restart), equals
  the offline scoring: the same frames unscored, the loss within `rtol` (1e-3, relative; values near 0 within
  a millionth of the threshold) on at least `stream_agreement` (99%) of the scored frames, the alarm equal on
  at least `alarm_agreement` (99.5%) of all frames.
- ``save``: where the kind has a file format (`save`), the file loads (`selforacle.monitors.load_monitor`) and
  the loaded monitor scores the recording equally, with the same thresholds and filter k.
- ``refusal``: a wrong input (a 2-D frame, a float frame, an empty frame online; a 2-D array, float frames, an
  empty batch offline) raises a `selforacle.errors.SelfOracleError` subclass (the CLI turns those into one line
  and exit status 2), not another exception and not a score. A documented exception is listed in
  `REFUSAL_ALLOWLIST` (or passed as `allow`) with its reason.
- ``determinism``: a second `build()` (the same seed) scores the recording equally.

`build` is called twice (the second time for ``determinism`` only); a kind whose offline path is not
frame-based declares `scores_recordings` and offers `score_recording(folder)` (as the forecaster does), and the
pipeline uses it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from selforacle.data.recordings import RecordingWriter, read_recording
from selforacle.errors import DataError, SelfOracleError
from selforacle.jpeg import decode_jpeg
from selforacle.oracle import OnlineOracle
from selforacle.restarts import restart_segments

#: The checks `check_monitor` runs, in order.
CHECKS: tuple[str, ...] = ("score", "stream", "save", "refusal", "determinism")
#: The wrong inputs of the ``refusal`` check.
REFUSAL_CASES: tuple[str, ...] = ("stream: a 2-D frame", "stream: a float frame", "stream: an empty frame",
                                  "score: a 2-D array", "score: float frames", "score: an empty batch")
#: (kind, refusal case) -> why that kind does not refuse that input with a SelfOracleError. Every entry is a known,
#: explained exception, not a pending failure; none is needed at present.
REFUSAL_ALLOWLIST: dict[tuple[str, str], str] = {}
#: The telemetry of a stream's first frame: nothing commanded yet (what the controller passes after a restart).
ZERO_COMMAND = {"steering": 0.0, "throttle": 0.0, "brake": 0.0}
#: The ``stream`` check's absolute tolerance, as a fraction of |theta(epsilon)|. Only values near 0 need it: a
#: sum of tail surprises far below its threshold (VAE-mahalanobis: 1e-8 where theta is 4) turns the float32
#: rounding of a batch of 32 against a batch of one (its latent code) into relative differences above 1e-3.
ABS_TOLERANCE = 1e-6
#: Epsilons whose thresholds the ``save`` check compares (besides the stored table).
COMPARED_EPSILONS = (0.01, 0.05, 0.1)


class CheckFailed(AssertionError):
    """A monitor failed one of `check_monitor`'s checks; `kind` and `check` name which."""

    def __init__(self, kind: str, check: str, message: str) -> None:
        super().__init__(f"{kind}: check {check!r} failed: {message}")
        self.kind, self.check = kind, check


@dataclass
class CheckReport:
    """What `check_monitor` ran: the checks passed, those skipped (with why) and the refusal cases allowed."""

    kind: str
    passed: list[str] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)
    allowed: dict[str, str] = field(default_factory=dict)
    #: Measured agreement of the ``stream`` check and the frames scored.
    details: dict[str, Any] = field(default_factory=dict)


# -- the recording ------------------------------------------------------------------------------------------------
def write_check_recording(root: str | os.PathLike, *, frames: int = 96, restarts: int = 2, episode: int = 5,
                          corruption: str = "fog", seed: int = 0, run: Mapping[str, Any] | None = None) -> Path:
    """Write a small synthetic recording for `check_monitor` and return its folder.

    Road frames (`selforacle.sim.synthetic.road_frames`) with `restarts` corrupted episodes of `episode` frames,
    each flagged as a misbehaviour and followed by more frames, so the car restarts after each (`restarts`
    restarts, `restart_segments`); the streams between them are about equally long. The telemetry varies (speed,
    steering, throttle), as a monitor that reads it expects; `run` is written as run.json when given (e.g.
    {"model": "dave2", "track": "lake"} for a kind that reads the driving model or the route).
    """
    import json

    from selforacle.sim.synthetic import CORRUPTIONS, road_frames

    if corruption not in CORRUPTIONS:
        raise DataError(f"corruption must be one of {', '.join(CORRUPTIONS)}, got {corruption!r}")
    if restarts < 2 or episode < 1 or frames < (restarts + 1) * (episode + 8):
        raise DataError(f"{frames} frames are too few for {restarts} restarts (at least 2) after episodes of "
                        f"{episode} frames")
    images = road_frames(frames, seed=seed)
    mis = np.zeros(frames, dtype=int)
    ends = np.linspace(0, frames, restarts + 2).round().astype(int)[1:-1]  # each episode's restart frame
    for end in ends:
        start = end - episode + 1
        images[start:end + 1] = CORRUPTIONS[corruption](images[start:end + 1], 0.8)
        mis[start:end + 1] = 1
    if restart_segments(mis)[-1] != restarts:
        raise DataError(f"internal: the recording restarts {restart_segments(mis)[-1]} times, not {restarts}")
    rng = np.random.default_rng(seed)
    t = np.arange(frames)
    speed = 18.0 + 4.0 * np.sin(t / 9.0)
    steering = np.clip(0.3 * np.sin(t / 25.0) + rng.normal(0.0, 0.02, frames), -1, 1)
    throttle = np.clip(0.3 + 0.1 * np.cos(t / 7.0), 0, 1)
    root = Path(root)
    with RecordingWriter(root, ("frame", "misbehaviour")) as writer:
        for i, image in enumerate(images):
            writer.write(image, steering=float(steering[i]), throttle=float(throttle[i]), brake=0.0,
                         speed=float(speed[i]), frame=i, misbehaviour=int(mis[i]))
    if run is not None:
        (root / "run.json").write_text(json.dumps(dict(run)))
    return root


# -- helpers ------------------------------------------------------------------------------------------------------
def kind_name(monitor: Any) -> str:
    """A label of a monitor for messages: its display name, else its kind, else its class."""
    from selforacle.monitors.registry import display_name_of

    try:
        return display_name_of(monitor) if hasattr(monitor, "kind") or hasattr(monitor, "display_name") \
            else type(monitor).__name__
    except Exception:  # a display name that fails is reported by the checks themselves
        return type(monitor).__name__


def _losses(table: Any) -> np.ndarray:
    return table["loss"].to_numpy(dtype=np.float64)


def offline(monitor: Any, recording: Path, epsilon: float) -> Any:
    """The recording scored as `selforacle monitor score` scores it (a table: loss, score, alarm per frame)."""
    from selforacle.monitors.pipeline import score_recording

    table, _ = score_recording(monitor, recording, epsilon=epsilon)
    return table


def telemetry_of(log: Any, t: int, new_stream: bool) -> dict[str, float]:
    """What the controller gives the oracle at frame t: the speed now and the last command (zeros at a stream's
    first frame)."""
    speed = float(log["speed"].iloc[t]) if "speed" in log else 0.0
    if new_stream:
        return {"speed": speed, **ZERO_COMMAND}
    return {"speed": speed, **{c: float(log[c].iloc[t - 1]) if c in log else 0.0 for c in ZERO_COMMAND}}


def online(monitor: Any, recording: Path, epsilon: float) -> tuple[np.ndarray, np.ndarray]:
    """The oracle stepped over the recording's decoded frames, reset at each restart as the controller does:
    the loss (NaN where None) and the alarm of every frame."""
    rec = read_recording(recording)
    log = rec.log
    streams = restart_segments(log["misbehaviour"].to_numpy() if "misbehaviour" in log else None, len(rec))
    oracle = OnlineOracle(monitor, epsilon)
    losses, alarms = [], []
    for t, path in enumerate(rec.paths("center")):
        new = t == 0 or streams[t] != streams[t - 1]
        if t and new:
            oracle.reset()
        frame = decode_jpeg(str(path))
        step = oracle.step(frame, telemetry_of(log, t, new)) if oracle.needs_telemetry else oracle.step(frame)
        losses.append(math.nan if step.loss is None else float(step.loss))
        alarms.append(int(step.alarm))
    return np.asarray(losses, dtype=np.float64), np.asarray(alarms, dtype=np.int64)


def _first_frame(recording: Path) -> np.ndarray:
    rec = read_recording(recording)
    return decode_jpeg(str(rec.paths("center")[0]))


def _wrong_inputs(monitor: Any, frame: np.ndarray) -> Iterator[tuple[str, str, np.ndarray]]:
    """(case, 'stream' or 'score', input) of each wrong input the ``refusal`` check tries."""
    yield REFUSAL_CASES[0], "stream", np.ascontiguousarray(frame[..., 0])
    yield REFUSAL_CASES[1], "stream", frame.astype(np.float32) / 255.0
    yield REFUSAL_CASES[2], "stream", np.zeros((0, 0, 3), dtype=np.uint8)
    if callable(getattr(monitor, "score", None)) and callable(getattr(monitor, "preprocess", None)):
        prepared = np.asarray(monitor.preprocess(frame))[None]
        yield REFUSAL_CASES[3], "score", np.ascontiguousarray(prepared[0, ..., 0] if prepared.ndim == 4 else
                                                              prepared[0])
        yield REFUSAL_CASES[4], "score", prepared.astype(np.float32) / 255.0
        yield REFUSAL_CASES[5], "score", prepared[:0]


def _agree(a: np.ndarray, b: np.ndarray, rtol: float, atol: float = 0.0) -> np.ndarray:
    return np.abs(a - b) <= rtol * np.maximum(np.abs(a), np.abs(b)) + atol


def _equal_scores(a: np.ndarray, b: np.ndarray, rtol: float) -> str | None:
    """None when a and b are equal (NaN at the same frames, values within rtol), else what differs."""
    if a.shape != b.shape:
        return f"{len(a)} against {len(b)} frames"
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    if (nan_a != nan_b).any():
        return f"scored at other frames ({int((nan_a != nan_b).sum())} differ, first {int(np.argmax(nan_a != nan_b))})"
    ok = ~nan_a
    bad = ~_agree(a[ok], b[ok], rtol)
    if bad.any():
        i = int(np.flatnonzero(ok)[np.argmax(bad)])
        return f"{int(bad.sum())} of {int(ok.sum())} scores differ (first: frame {i}, {a[i]!r} against {b[i]!r})"
    return None


# -- the suite ----------------------------------------------------------------------------------------------------
def check_monitor(build: Callable[[], Any], recording: str | os.PathLike, *, tmp_dir: str | os.PathLike,
                  name: str | None = None, epsilon: float = 0.05, checks: Sequence[str] = CHECKS,
                  rtol: float = 1e-3, atol: float | None = None, stream_agreement: float = 0.99,
                  alarm_agreement: float = 0.995, equal_rtol: float = 1e-6,
                  allow: Mapping[str, str] | None = None) -> CheckReport:
    """Run `CHECKS` (or those named in `checks`) on the monitor `build()` returns; raise `CheckFailed` at the first
    failure, else return a `CheckReport`.

    Parameters
    ----------
    build : a zero-argument callable returning a fitted monitor (a `selforacle.monitors.base.Monitor`, or any
        object the oracle and `score_recording` take: `threshold`, `filter_k_`, `stream`, `reads_telemetry`,
        `scores_recordings`, and `preprocess` + `score` or `score_recording`). Called again, with the same seed,
        for ``determinism``.
    recording : a recording folder with a misbehaviour column and restarts (`write_check_recording`).
    tmp_dir : where the ``save`` check writes its file.
    name : the kind's name in messages and in `REFUSAL_ALLOWLIST` (default: the monitor's display name).
    epsilon : false-alarm rate of the alarms compared.
    rtol, atol, stream_agreement, alarm_agreement : the ``stream`` check's tolerance: online and offline losses
        within `rtol` (relative) or `atol` (absolute; default a millionth of |theta(epsilon)|, for values near 0
        far below the threshold) on at least `stream_agreement` of the scored frames, alarms equal on
        `alarm_agreement` of all frames.
    equal_rtol : tolerance of "equal" in ``save`` and ``determinism`` (float noise only).
    allow : refusal case -> reason, for this call, beside `REFUSAL_ALLOWLIST`.
    """
    unknown = set(checks) - set(CHECKS)
    if unknown:
        raise DataError(f"unknown check(s) {', '.join(sorted(unknown))}; valid: {', '.join(CHECKS)}")
    recording, tmp_dir = Path(recording), Path(tmp_dir)
    monitor = build()
    kind = name or kind_name(monitor)
    report = CheckReport(kind)

    def fail(check: str, message: str) -> CheckFailed:
        return CheckFailed(kind, check, message)

    rec = read_recording(recording)
    n = len(rec)
    if "misbehaviour" not in rec.log or restart_segments(rec.log["misbehaviour"].to_numpy())[-1] < 1:
        raise DataError(f"{recording}: check_monitor needs a recording with restarts (write_check_recording)")
    try:
        table = offline(monitor, recording, epsilon)
    except Exception as exc:
        raise fail("score", f"scoring the recording raised {type(exc).__name__}: {exc}") from exc
    loss = _losses(table)

    if "score" in checks:
        if len(loss) != n:
            raise fail("score", f"{len(loss)} losses for {n} frames")
        if np.isinf(loss).any():
            raise fail("score", f"infinite loss at frames {np.flatnonzero(np.isinf(loss))[:5].tolist()}")
        if not np.isfinite(loss).any():
            raise fail("score", f"no frame of {n} scored")
        k = getattr(monitor, "filter_k_", None)
        if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
            raise fail("score", f"filter_k_ must be a positive integer, got {k!r}")
        for eps in COMPARED_EPSILONS:
            if not math.isfinite(float(monitor.threshold(eps))):
                raise fail("score", f"threshold({eps}) is {monitor.threshold(eps)!r}")
        report.details["scored_frames"] = int(np.isfinite(loss).sum())
        report.passed.append("score")

    if "stream" in checks:
        try:
            streamed, alarms = online(monitor, recording, epsilon)
        except Exception as exc:
            raise fail("stream", f"stepping the oracle raised {type(exc).__name__}: {exc}") from exc
        off_nan, on_nan = np.isnan(loss), np.isnan(streamed)
        if (off_nan != on_nan).any():
            where = np.flatnonzero(off_nan != on_nan)
            raise fail("stream", f"{len(where)} frames scored only {'online' if on_nan[where[0]] == 0 else 'offline'}"
                                 f" or only the other way (first: frame {int(where[0])}; offline NaN at "
                                 f"{np.flatnonzero(off_nan)[:12].tolist()}, online at "
                                 f"{np.flatnonzero(on_nan)[:12].tolist()})")
        ok = ~off_nan
        floor = ABS_TOLERANCE * abs(float(monitor.threshold(epsilon))) if atol is None else float(atol)
        agree = _agree(streamed[ok], loss[ok], rtol, floor)
        share = float(agree.mean()) if ok.any() else 1.0
        if share < stream_agreement:
            i = int(np.flatnonzero(ok)[np.argmax(~agree)])
            raise fail("stream", f"online and offline losses agree within {rtol:g} on {share:.1%} of the scored "
                                 f"frames, under {stream_agreement:.1%} (first: frame {i}, online {streamed[i]!r}, "
                                 f"offline {loss[i]!r})")
        same = float((alarms == table["alarm"].to_numpy()).mean())
        if same < alarm_agreement:
            raise fail("stream", f"online and offline alarms equal on {same:.1%} of the frames, under "
                                 f"{alarm_agreement:.1%}")
        report.details.update(stream_loss_agreement=share, stream_alarm_agreement=same)
        report.passed.append("stream")

    if "save" in checks:
        if not callable(getattr(monitor, "save", None)):
            report.skipped["save"] = f"{type(monitor).__name__} has no file format (no save)"
        else:
            from selforacle.monitors import load_monitor

            path = tmp_dir / f"check-{kind.lower().replace(' ', '-').replace('/', '-')}.pt"
            try:
                monitor.save(path)
                loaded = load_monitor(path)
            except Exception as exc:
                raise fail("save", f"saving and loading raised {type(exc).__name__}: {exc}") from exc
            differ = _equal_scores(_losses(offline(loaded, recording, epsilon)), loss, equal_rtol)
            if differ:
                raise fail("save", f"the loaded monitor's scores differ: {differ}")
            if int(loaded.filter_k_) != int(monitor.filter_k_):
                raise fail("save", f"filter_k_ {loaded.filter_k_} after loading, {monitor.filter_k_} before")
            stored = dict(getattr(monitor, "thresholds_", {}) or {})
            for eps in (*stored, *COMPARED_EPSILONS):
                a, b = float(loaded.threshold(eps)), float(monitor.threshold(eps))
                if not math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12):
                    raise fail("save", f"threshold({eps}) is {a!r} after loading, {b!r} before")
            report.passed.append("save")

    if "refusal" in checks:
        allowed = {**{case: why for (k, case), why in REFUSAL_ALLOWLIST.items() if k == kind}, **(allow or {})}
        frame = _first_frame(recording)
        for case, path, bad in _wrong_inputs(monitor, frame):
            try:
                if path == "stream":
                    oracle = OnlineOracle(monitor, epsilon)
                    tel = {"speed": 0.0, **ZERO_COMMAND}
                    got = oracle.step(bad, tel) if oracle.needs_telemetry else oracle.step(bad)
                else:
                    got = monitor.score(bad, np.zeros(len(bad), dtype=np.int64))
            except SelfOracleError:
                continue
            except Exception as exc:
                if case in allowed:
                    report.allowed[case] = allowed[case]
                    continue
                raise fail("refusal", f"{case} ({bad.dtype} {bad.shape}) raised {type(exc).__name__}: {exc} "
                                      "(expected a selforacle.errors.SelfOracleError, e.g. DataError)") from exc
            if case in allowed:
                report.allowed[case] = allowed[case]
                continue
            raise fail("refusal", f"{case} ({bad.dtype} {bad.shape}) was accepted (gave {got!r:.80}); expected a "
                                  "selforacle.errors.SelfOracleError, e.g. DataError")
        report.passed.append("refusal")

    if "determinism" in checks:
        try:
            again = offline(build(), recording, epsilon)
        except Exception as exc:
            raise fail("determinism", f"the second build raised {type(exc).__name__}: {exc}") from exc
        differ = _equal_scores(_losses(again), loss, equal_rtol)
        if differ:
            raise fail("determinism", f"a second build with the same seed scores otherwise: {differ}")
        report.passed.append("determinism")
    return report


__all__ = ["CHECKS", "REFUSAL_ALLOWLIST", "REFUSAL_CASES", "CheckFailed", "CheckReport", "check_monitor",
           "write_check_recording"]
