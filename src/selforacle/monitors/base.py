"""The one interface every monitor implements: fit on nominal frames, score frames, stream, save and load.

Subclasses implement `_fit`, `_score`, `_state_dict`/`_load_state_dict` and optionally `_stream`; the base owns
the calibration split, the threshold fit (gamma or conformal), the thresholds, the choice of the filter k, the
optional trend filter and the file format (in the manner of PyOD's one base class for many detectors). Higher
scores mean more anomalous.

With `filter="trend"` the monitor's score is the *rise* of its causally filtered raw error
(`selforacle.filters.trend`), computed per run inside `score` and `stream`; its `filter_k_` is then 1 (the
trend already smooths) and `smooth_k_` is the k of the mean inside the trend. Trends can be negative, so their
threshold is conformal by default (a gamma is still fitted, on a scale shifted above 0, for `monitor info`).

Frames passed to `fit` and `score` are *prepared*: the output of `monitor.preprocess` applied to each camera
frame (use it as the `transform` of `selforacle.data.recordings.load_frames`). `stream().push` takes raw frames.
"""

from __future__ import annotations

import os
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
import torch

from selforacle.data.preprocessing import Preprocessing, check_camera_frame, check_prepared_frames
from selforacle.errors import DataError, NotFittedError
from selforacle.fileio import load_tagged, replacing
from selforacle.filters import TREND_HORIZON, TREND_WINDOW, Trend
from selforacle.monitors.calibration import Calibrated, calibration_mask, split_in_place
from selforacle.monitors.streams import FrameStream, TrendStream
from selforacle.provenance import of_payload, stamp
from selforacle.threshold import (
    DEFAULT_EPSILONS,
    THRESHOLD_METHODS,
    GammaFit,
)

#: Values of `Monitor.trained_on`.
NOMINAL = "nominal"
LABELLED_RUNS = "labelled-runs"
FORMAT = "selforacle-monitor"
#: 2 added threshold_method, filter/trend parameters and the calibration errors (version 1 files still load).
FORMAT_VERSION = 2
FILTERS: tuple[str, ...] = ("mean", "trend")
#: KS statistic above which `info` says the gamma fits poorly.
POOR_GAMMA_KS = 0.1


class Monitor(Calibrated, ABC):
    """Base class of all monitors (reconstructors and DeepRoad).

    Attributes (after fit or load)
    ------------------------------
    gamma_ : GammaFit of the calibration errors.
    thresholds_ : {epsilon: theta} for the stored epsilons.
    filter_k_ : moving-average length of the time-aware filter.
    training_ : summary of the training data (frames, runs, calibration frames, epochs, losses).
    """

    kind: ClassVar[str] = "base"
    #: Preceding frames needed before a frame can be scored (sequence-based models).
    context_frames: ClassVar[int] = 0
    # -- declarations: what callers (the CLI, the study, the online oracle) ask instead of the kind's name --
    #: What it is trained on: `NOMINAL` frames (the study fits it once on the collected nominal data) or
    #: `LABELLED_RUNS` (runs of any condition with their misbehaviour labels: fitted, and scored recording by
    #: recording, by the study's forecaster step after the grid is scored).
    trained_on: ClassVar[str] = NOMINAL
    #: It watches a driving model (white-box): it takes `driving_model` and `check_driving_model` refuses another.
    watches_driving_model: ClassVar[bool] = False
    #: Where the study collects side-camera frames, it trains the kind on them too, as one more group (False: a
    #: sequence model, which reads consecutive centre frames only).
    trains_on_side_cameras: ClassVar[bool] = True
    #: A stand-in or baseline: reported beside the other kinds but never ranked among them (DeepRoad's).
    ranked: ClassVar[bool] = True
    #: The study offers its trend variant `<kind>-trend` (False where the kind's display name cannot be renamed).
    offers_trend: ClassVar[bool] = True
    #: It reads the car's telemetry beside the frames: online its stream takes `push(frame, telemetry)` (the
    #: forecaster); False: the frames alone.
    reads_telemetry: ClassVar[bool] = False
    #: Offline it scores a whole recording folder (`score_recording(folder)`, the forecaster: frames, telemetry and
    #: route) instead of the prepared frames (`preprocess`, then `score`).
    scores_recordings: ClassVar[bool] = False

    def __init__(
        self,
        *,
        epochs: int = 10,
        samples_per_epoch: int | None = None,
        batch_size: int = 64,
        learning_rate: float = 1e-3,
        seed: int = 0,
        calibration_split: float = 0.2,
        calibration_blocks: int = 1,
        filter_k: int | None = None,
        augment: bool = True,
        photometric_augment: bool = True,
        crop_top: int = 60,
        crop_bottom: int = 25,
        height: int = 80,
        width: int = 160,
        threshold_method: str | None = None,
        filter: str = "mean",
        trend_horizon: int = TREND_HORIZON,
        trend_window: int = TREND_WINDOW,
    ) -> None:
        self.epochs = epochs
        self.samples_per_epoch = samples_per_epoch
        self.batch_size = batch_size
        self.learning_rate = learning_rate
        self.seed = seed
        self.calibration_split = calibration_split
        self.calibration_blocks = calibration_blocks
        self.filter_k = filter_k
        self.augment = augment
        self.photometric_augment = photometric_augment
        self.crop_top = crop_top
        self.crop_bottom = crop_bottom
        self.height = height
        self.width = width
        self.threshold_method = threshold_method
        self.filter = filter
        self.trend_horizon = trend_horizon
        self.trend_window = trend_window

    # -- parameters ---------------------------------------------------------------------------------------
    @classmethod
    def _param_names(cls) -> list[str]:
        from selforacle.monitors.validation import param_defaults

        return list(param_defaults(cls))

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters (scikit-learn style)."""
        return {name: getattr(self, name) for name in self._param_names()}

    @property
    def preprocessing(self) -> Preprocessing:
        return Preprocessing(self.crop_top, self.crop_bottom, self.height, self.width)

    def preprocess(self, frame: np.ndarray) -> np.ndarray:
        """Raw RGB uint8 camera frame -> prepared frame (uint8) that `fit` and `score` take; DataError for a frame
        that is not RGB uint8 (H, W, 3)."""
        return self.preprocessing(check_camera_frame(frame))

    # -- to implement -------------------------------------------------------------------------------------
    @abstractmethod
    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        """Train on prepared nominal frames; return a summary (e.g. losses per epoch)."""

    @abstractmethod
    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """Per-frame error of prepared frames (NaN where a frame cannot be scored)."""

    @abstractmethod
    def _state_dict(self) -> dict[str, Any]:
        """Learned state as tensors and plain Python values (loadable with weights_only=True)."""

    @abstractmethod
    def _load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what `_state_dict` returned."""

    def _check_state(self, path: str | os.PathLike, state: dict[str, Any]) -> None:
        """Check a loaded file's state against these parameters before `_load_state_dict` builds anything.

        Raise `selforacle.filecheck.FileContentError`; see `filecheck.check_tensors`.
        """
        return None

    def _fit_score(self, train_frames: np.ndarray, train_groups: np.ndarray, cal_frames: np.ndarray,
                   cal_groups: np.ndarray) -> None:
        """Fit what the score needs beyond the trained model (a latent density, reference distributions)."""
        return None  # the plain error needs nothing more

    def _adopt(self, pretrained: Monitor) -> dict[str, Any]:
        """Take over the learned state of a fitted monitor of the same kind; return its training summary."""
        pretrained._check_fitted()
        if pretrained.kind != self.kind:
            raise DataError(f"cannot adopt a {pretrained.kind} monitor's state into a {self.kind} monitor")
        self._load_state_dict(pretrained._state_dict())
        keep = set(pretrained.training_) - {"frames", "runs", "training_frames", "calibration_frames",
                                             "extra_training_frames", "gamma_fitted_on", "calibration_error_mean"}
        return {k: pretrained.training_[k] for k in keep}

    def _stream(self) -> FrameStream:
        """A fresh online scorer of the raw error (subclasses with state across frames override this)."""
        return FrameStream(self)

    def stream(self) -> FrameStream | TrendStream:
        """A fresh online scorer that takes raw frames one at a time (the trend of the raw error with filter=trend)."""
        self._check_fitted()
        inner = self._stream()
        if self.filter == "trend":
            return TrendStream(inner, Trend(self.smooth_k_, int(self.trend_horizon), int(self.trend_window)))
        return inner

    # -- online, in a closed loop (defaults; a kind made of members or watching a driving model overrides) --
    def for_run(self, model: str, track: str | None = None, direction: str = "normal") -> Monitor:
        """What watches a run driven by `model` on `track` in `direction`: the monitor itself by default."""
        return self

    def online_parts(self) -> list[Any]:
        """The monitors an online monitor is made of (none: a plain monitor is its own only part)."""
        return []

    def onnx_parts(self) -> dict[str, torch.Tensor]:
        """Networks that batched scoring may run on onnxruntime (attribute path -> example input); none by default."""
        return {}

    def match_offline_stride(self) -> None:
        """Score online the frames that offline scoring scores (nothing to do for a kind that scores every frame)."""
        return None

    def check_recording(self, folder: str | os.PathLike) -> None:
        """DataError for a recording this monitor must not score (none by default; a white-box kind checks the
        driving model its run.json names)."""
        return None

    # -- public API ---------------------------------------------------------------------------------------
    def _check_params(self) -> None:
        if not 0 <= self.calibration_split < 1:
            raise DataError(f"calibration_split must be in [0, 1), got {self.calibration_split}")
        for name in ("epochs", "batch_size", "calibration_blocks"):
            if int(getattr(self, name)) < 1:
                raise DataError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.samples_per_epoch is not None and int(self.samples_per_epoch) < 1:
            raise DataError(f"samples_per_epoch must be >= 1 or None, got {self.samples_per_epoch}")
        if self.filter_k is not None and int(self.filter_k) < 1:
            raise DataError(f"filter_k must be >= 1, got {self.filter_k}")
        if self.threshold_method is not None and self.threshold_method not in THRESHOLD_METHODS:
            raise DataError(f"threshold_method must be one of {', '.join(THRESHOLD_METHODS)}, got {self.threshold_method!r}")
        if self.filter not in FILTERS:
            raise DataError(f"filter must be one of {', '.join(FILTERS)}, got {self.filter!r}")
        for name in ("trend_horizon", "trend_window"):
            if int(getattr(self, name)) < 1:
                raise DataError(f"{name} must be >= 1, got {getattr(self, name)}")

    def fit(self, frames: np.ndarray, groups: np.ndarray | None = None, *, progress: bool = False,
            extra_training: np.ndarray | None = None,
            epsilons: tuple[float, ...] = DEFAULT_EPSILONS, pretrained: Monitor | None = None) -> Monitor:
        """Train on prepared nominal frames, then fit the gamma on the calibration split and set thresholds.

        `groups` gives each frame's run (sequence models never cross runs; each run's last
        `calibration_split` fraction is held out, or that fraction of each of its `calibration_blocks` equal
        segments). With calibration_split = 0 the gamma is fitted on the training errors, as in the paper (they run low: the model has seen those frames). `pretrained`, a
        fitted monitor of the same kind trained on the same frames, lends its network instead of training one
        (to compare score options on one network); the score and the threshold are fitted afresh.
        """
        self._check_params()
        frames = np.asarray(frames)
        if frames.ndim != 4 or frames.shape[0] == 0:
            raise DataError(f"expected prepared frames of shape (N, H, W, C) with N > 0, got {frames.shape}")
        groups = np.zeros(len(frames), dtype=np.int64) if groups is None else np.asarray(groups)
        if len(groups) != len(frames):
            raise DataError(f"{len(groups)} group labels for {len(frames)} frames")
        cal = calibration_mask(groups, self.calibration_split, int(self.calibration_blocks))
        n_train = int((~cal).sum())
        if n_train < 2:
            raise DataError(f"too few training frames ({n_train}) after the calibration split")
        train_groups, cal_groups = groups[~cal], groups[cal]
        with split_in_place(frames, cal) as (train_frames, cal_frames):  # no copy of a large set of frames
            n_extra = 0
            if extra_training is not None and len(extra_training):
                n_extra = len(extra_training)
                train_frames = np.concatenate([train_frames, extra_training])
                train_groups = np.concatenate([train_groups, np.full(n_extra, int(groups.max()) + 1)])
            with torch.random.fork_rng(devices=[]):  # seeded for this fit only: the caller's torch RNG is kept
                torch.manual_seed(self.seed)
                summary = (self._fit(train_frames, train_groups, progress) if pretrained is None
                           else self._adopt(pretrained))
            if not cal.any():  # the paper's way: the gamma on the training errors
                cal_frames, cal_groups = train_frames[:n_train], train_groups[:n_train]
            self._fit_score(train_frames, train_groups, cal_frames, cal_groups)
            errors = self._score(cal_frames, cal_groups)
        finite = self._calibrate(errors, cal_groups, epsilons)
        self.provenance_ = stamp(self.seed)
        self.training_ = {
            "frames": int(len(frames)), "runs": int(len(np.unique(groups))), "training_frames": n_train,
            "calibration_frames": int(cal.sum()), "extra_training_frames": n_extra,
            "gamma_fitted_on": "calibration split" if cal.any() else "training errors (paper)",
            "calibration_error_mean": float(finite.mean()), **summary,
        }
        return self

    def score(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """Per-frame error of prepared frames (its trend per run with filter=trend); NaN where not scored. Never augments.

        DataError for anything but a non-empty batch of prepared frames (uint8, the shape `preprocess` gives).
        """
        self._check_fitted()
        own = type(self).preprocess is not Monitor.preprocess  # a kind with its own preparation: its own form
        frames = check_prepared_frames(frames, None if own else self.preprocessing.shape)
        groups = np.zeros(len(frames), dtype=np.int64) if groups is None else np.asarray(groups)
        return self.apply_filter(self._score(frames, groups), groups)

    def score_mask(self, groups: np.ndarray) -> np.ndarray:
        """True for the frames that scoring needs prepared (all by default; a strided monitor needs fewer).

        A caller can prepare only these frames and score them with `score_rows`, which gives what `score`
        gives on all the frames.
        """
        return np.ones(len(groups), dtype=bool)

    def score_selected(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """Scores of the prepared frames that `score_mask` selected, for a monitor that scores each selected frame
        from the frames given: `score_selected(frames[mask])` equals `score(frames, groups)[mask]`."""
        return self.score(frames, groups)

    def score_rows(self, frames: np.ndarray, rows: np.ndarray, groups: np.ndarray) -> np.ndarray:
        """Scores of all the frames of `groups` (NaN where not scored) from only the prepared frames at `rows`,
        the ones `score_mask(groups)` selects: equal to `score(all frames, groups)`."""
        out = np.full(len(groups), np.nan)
        if len(rows):
            out[rows] = self.score_selected(frames)
        return out

    def _check_fitted(self) -> None:
        if self.gamma_ is None:
            raise NotFittedError(f"this {type(self).__name__} is not fitted yet: call fit() or load a monitor file")

    def save(self, path: str | os.PathLike) -> None:
        """Write weights, parameters, preprocessing, gamma, thresholds and filter k to one file, atomically."""
        self._check_fitted()
        payload = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "kind": self.kind,
            "params": {k: v for k, v in self.get_params().items()},
            "preprocessing": self.preprocessing.to_dict(),
            "gamma": self.gamma_.to_dict(),
            "thresholds": [[float(e), float(t)] for e, t in self.thresholds_.items()],
            "filter_k": int(self.filter_k_),
            "training": self.training_,
            "provenance": getattr(self, "provenance_", None) or stamp(self.seed),
            "threshold_method": self.threshold_method_,
            "gamma_shift": float(self.gamma_shift_),
            "smooth_k": int(self.smooth_k_),
            "calibration": {"errors": torch.from_numpy(self.calibration_errors_.copy()),
                            "groups": torch.from_numpy(self.calibration_groups_.copy())},
            "state": self._state_dict(),
        }
        with replacing(path) as tmp:
            torch.save(payload, tmp)

    @classmethod
    def from_payload(cls, payload: dict[str, Any]) -> Monitor:
        """Rebuild a fitted monitor from a loaded file payload."""
        monitor = cls(**payload["params"])
        monitor._load_state_dict(payload["state"])
        monitor.gamma_ = GammaFit.from_dict(payload["gamma"])
        monitor.thresholds_ = {float(e): float(t) for e, t in payload["thresholds"]}
        monitor.filter_k_ = int(payload["filter_k"])
        monitor.training_ = dict(payload["training"])
        monitor.provenance_ = of_payload(payload)
        monitor.format_version_ = int(payload.get("format_version", FORMAT_VERSION))
        monitor.gamma_shift_ = float(payload.get("gamma_shift", 0.0))
        monitor.smooth_k_ = int(payload.get("smooth_k", monitor.filter_k_))
        calibration = payload.get("calibration")
        monitor.calibration_errors_ = monitor.calibration_groups_ = monitor.conformal_ = None
        if calibration is not None:  # format 2: the conformal fit is rebuilt from the stored errors
            monitor.calibration_errors_ = calibration["errors"].double().numpy()
            monitor.calibration_groups_ = calibration["groups"].long().numpy()
            monitor._calibration_scores()
        return monitor

    def info(self) -> dict[str, Any]:
        """What `selforacle monitor info` prints."""
        self._check_fitted()
        gamma_fit = self.gamma_.describe()
        if self.gamma_shift_:
            gamma_fit += f" (fitted to scores + {self.gamma_shift_:.4g}: they reach 0 or below)"
        if self.gamma_.ks_statistic >= POOR_GAMMA_KS:
            gamma_fit += (f"; the gamma fits poorly (KS {self.gamma_.ks_statistic:.3f} >= {POOR_GAMMA_KS}): "
                          "prefer --threshold-method conformal")
        conformal = getattr(self, "conformal_", None)
        return {
            "kind": self.kind, "format_version": getattr(self, "format_version_", FORMAT_VERSION), "params": self.get_params(),
            "preprocessing": self.preprocessing.to_dict(), "training": self.training_,
            "gamma": self.gamma_.to_dict(), "gamma_fit": gamma_fit,
            "threshold_method": self.threshold_method_,
            "conformal": conformal.describe() if conformal is not None else None,
            "filter": (f"trend: mean of the last {self.trend_window} causal means (k={self.smooth_k_}) minus the "
                       f"mean of {self.trend_window} values {self.trend_horizon} frames earlier"
                       if self.filter == "trend" else f"mean of the last {self.filter_k_} errors"),
            "thresholds": self.thresholds_, "filter_k": self.filter_k_,
            "provenance": getattr(self, "provenance_", None) or stamp(self.seed),
        }


def read_monitor_file(path: str | os.PathLike) -> dict[str, Any]:
    """Load a monitor file safely (no code runs: weights_only=True) and check its format and version."""
    payload = load_tagged(path, FORMAT, "monitor")
    version = payload.get("format_version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise DataError(f"{path}: field 'format_version': must be an integer, got {version!r:.40}")
    if version > FORMAT_VERSION:
        raise DataError(f"{path} has format version {payload['format_version']}; this SelfOracle reads up to "
                        f"{FORMAT_VERSION}: upgrade selforacle")
    return payload
