"""DeepRoad's online input validation as a monitor kind (the paper's baseline, 5.4.4), fast and within memory.

Each prepared frame goes through VGG19 up to block4_conv1; its content (block3_conv2 activations) and style
(Gram matrix of block4_conv1) are concatenated (1,064,960 values at 224x224, 431,104 at 120x90), projected to
3 dimensions by a PCA fitted on `pca_frames` sampled training frames, and scored by the mean Euclidean distance
to the k nearest of those training frames in the 3-D space (k = N/6 by default: 500 for 3,000 frames).

Memory: features are extracted in batches and streamed into an incremental PCA (`StreamingPCA`, the update of
scikit-learn's IncrementalPCA, `pca_batch` frames at a time), never held all at once (the naive feature matrix for 3,000 frames at 224x224 is 12.8 GB); the 3-D
training points are then computed in a second pass. Nearest neighbours use scikit-learn's KD-tree.

Weights: real DeepRoad needs torchvision's VGG19 ImageNet state dict (`vgg_weights=PATH`). Without it the
monitor refuses to fit unless a documented stand-in is chosen (`standin=`, see `STANDINS`); a stand-in is
labelled as such in `display_name`, `label`, `info()` and the training summary, never as "DeepRoad".

Cost: `score_stride` N scores only every N-th frame of each run (the others are NaN = not scored); the filter
then carries a scored frame's error over the unscored ones (k is at least N: the base's `_choose_k` converts a k
chosen on scored frames to frames).
"""

from __future__ import annotations

import math
import os
import time
from typing import Any, ClassVar

import numpy as np
import torch
from sklearn.neighbors import NearestNeighbors
from tqdm.auto import tqdm

from selforacle.data.preprocessing import Preprocessing
from selforacle.errors import DataError, UnknownIdError
from selforacle.monitors.base import Monitor
from selforacle.monitors.calibration import stride_mask
from selforacle.monitors.vgg import VGG19Features, feature_dim, load_vgg19_weights, weights_fingerprint

#: Documented stand-ins for the ImageNet weights: id -> what its outputs are labelled with.
STANDINS: dict[str, str] = {
    "random-vgg19": "random VGG19",  # seeded Kaiming-normal VGG19 (torchvision's init): random conv features
}
#: Settings the study uses for DeepRoad (see docs/deeproad.md and benchmarks/results-deeproad.md).
#: Stride 24 = at least one scored frame in every 30-frame window, one every 2 s at 12 fps; DeepRoad at 120x90
#: costs ~50x SAE per scored frame, so stride 24 keeps it near 2x SAE per recorded frame (under a third of the study).
STUDY_PARAMS: dict[str, Any] = {"input_size": "120x90", "score_stride": 24, "pca_frames": 1000}
#: The quick study's (`selforacle study --quick`, minutes in all): fewer PCA frames, a longer stride.
QUICK_PARAMS: dict[str, Any] = {"input_size": "120x90", "score_stride": 10, "pca_frames": 300}
#: The SelfOracle paper's re-implementation, for a full-cost run.
PAPER_PARAMS: dict[str, Any] = {"input_size": "224", "score_stride": 1, "pca_frames": 3000}
N_COMPONENTS = 3
#: Columns per chunk when forming the small Gram matrix of a wide batch (bounds the float64 temporaries).
GRAM_CHUNK = 1 << 16


class StreamingPCA:
    """Incremental PCA (Ross et al. 2008, the update of scikit-learn's IncrementalPCA) for very wide batches.

    Each `partial_fit` stacks the previous components (scaled by their singular values), the centred batch and
    a mean-correction row, and keeps the top `n_components` right singular vectors of that (b + k + 1) x D
    matrix. Its SVD is taken through the (b + k + 1)^2 Gram matrix in float64, computed over column chunks:
    LAPACK's SVD of a 54 x 1,000,000 matrix takes seconds, the Gram route a fraction of one, with the same
    leading components (checked against scikit-learn in the tests).
    """

    def __init__(self, n_components: int) -> None:
        self.n_components = n_components
        self.n_samples_seen_ = 0
        self.mean_: torch.Tensor | None = None
        self.components_: torch.Tensor | None = None
        self.singular_values_: torch.Tensor | None = None
        self.total_ss_ = 0.0  # sum of squared deviations from the mean, over all columns

    @staticmethod
    def _gram(a: torch.Tensor) -> torch.Tensor:
        """a a^T in float64, over column chunks (never a float64 copy of the whole of `a`)."""
        gram = torch.zeros(a.shape[0], a.shape[0], dtype=torch.float64)
        for start in range(0, a.shape[1], GRAM_CHUNK):
            block = a[:, start:start + GRAM_CHUNK].double()
            gram += block @ block.T
        return gram

    def _top_right_singular(self, a: torch.Tensor, gram: torch.Tensor) -> None:
        """Keep the top singular values and right singular vectors (k x D, float32) of the wide matrix `a`."""
        k = self.n_components
        eigval, eigvec = torch.linalg.eigh(gram)  # ascending
        eigval, eigvec = eigval.flip(0)[:k].clamp_min(0), eigvec.flip(1)[:, :k]
        sing = eigval.sqrt()
        inv = torch.where(sing > 0, 1.0 / sing, torch.zeros_like(sing))
        comps = torch.empty(k, a.shape[1], dtype=torch.float32)
        for start in range(0, a.shape[1], GRAM_CHUNK):
            block = a[:, start:start + GRAM_CHUNK].double()
            comps[:, start:start + GRAM_CHUNK] = ((eigvec.T @ block) * inv[:, None]).float()
        # deterministic signs: the largest-magnitude entry of each component positive
        signs = torch.where(comps.gather(1, comps.abs().argmax(dim=1, keepdim=True)) < 0, -1.0, 1.0)
        self.singular_values_, self.components_ = sing, comps * signs

    def partial_fit(self, x: np.ndarray | torch.Tensor) -> StreamingPCA:
        """Update with a batch (b, D) of at least n_components rows."""
        x = torch.as_tensor(x, dtype=torch.float32)
        b = x.shape[0]
        if b < self.n_components:
            raise DataError(f"a PCA batch needs at least {self.n_components} rows, got {b}")
        batch_mean = x.mean(dim=0, dtype=torch.float64)
        n_old = self.n_samples_seen_
        if n_old == 0:
            stacked = x - batch_mean.float()
            gram = self._gram(stacked)
            self.total_ss_ = float(gram.trace())
            self.mean_ = batch_mean
        else:
            k = self.n_components
            n_total = n_old + b
            diff = self.mean_ - batch_mean
            correction = (math.sqrt(n_old * b / n_total) * diff).float()
            stacked = torch.cat([self.singular_values_.float()[:, None] * self.components_,
                                 x - batch_mean.float(), correction[None]])
            gram = self._gram(stacked)
            self.total_ss_ += float(gram[k:k + b, k:k + b].trace()) + n_old * b / n_total * float((diff ** 2).sum())
            self.mean_ = self.mean_ - diff * (b / n_total)
        self._top_right_singular(stacked, gram)
        self.n_samples_seen_ = n_old + b
        return self

    @property
    def explained_variance_ratio_(self) -> list[float]:
        """Fraction of the total variance along each component."""
        total = self.total_ss_ if self.total_ss_ > 0 else 1.0
        return [float(v) ** 2 / total for v in self.singular_values_]


def study_params(vgg_weights: str | None = None, standin: str | None = None, *, quick: bool = False,
                 **overrides: Any) -> dict[str, Any] | None:
    """`make("deeproad", **study_params(...))` arguments for the study; None when neither weights nor stand-in.

    None means DeepRoad is skipped with a notice (the study never fails for want of weights). With weights the
    stand-in is ignored: real features always win.
    """
    if vgg_weights is None and standin is None:
        return None
    preset = QUICK_PARAMS if quick else STUDY_PARAMS
    return {**preset, "vgg_weights": vgg_weights, "standin": None if vgg_weights else standin, **overrides}


def parse_input_size(value: str | int) -> tuple[int, int]:
    """'224' -> (224, 224); '120x90' (width x height, as in the DeepRoad paper) -> (90, 120) as (height, width)."""
    text = str(value).strip().lower()
    try:
        if "x" in text:
            w, h = (int(p) for p in text.split("x"))
        else:
            w = h = int(text)
    except ValueError:
        raise DataError(f"input_size must be like '224' or '120x90' (width x height), got {value!r}") from None
    if h < 32 or w < 32:
        raise DataError(f"input_size {value!r} is too small for VGG19 (need at least 32x32)")
    return h, w


class DeepRoad(Monitor):
    """DeepRoad baseline: VGG19 content + style features, PCA to 3-D, mean distance to k nearest training frames.

    Parameters (besides the base's)
    -------------------------------
    vgg_weights : path of a torchvision VGG19 ImageNet state dict (real DeepRoad).
    standin : id of a documented stand-in (`STANDINS`) used when no weights are given; labelled as such.
    input_size : '224' (224x224, as the SelfOracle re-implementation) or '120x90' (the DeepRoad paper's).
    pca_frames : training frames sampled for the PCA and as the k-NN reference points (3,000 in the paper).
    k_neighbours : k of the mean k-NN distance; None = max(1, N // 6).
    score_stride : score every N-th frame of each run only (others NaN).
    pca_batch : frames per IncrementalPCA step (memory ~ pca_batch x feature dim x 4 bytes, a few times).
    batch_size : frames per VGG19 forward pass. `epochs` is accepted and ignored (nothing is trained).
    """

    kind: ClassVar[str] = "deeproad"
    #: The baseline (real or a labelled stand-in) is reported beside the ranked kinds; its display name is a
    #: property (the stand-in's label), so the study offers no trend variant of it.
    ranked: ClassVar[bool] = False
    offers_trend: ClassVar[bool] = False

    def __init__(self, *, vgg_weights: str | None = None, standin: str | None = None, input_size: str | None = "224",
                 pca_frames: int = 3000, k_neighbours: int | None = None, score_stride: int = 1,
                 pca_batch: int = 50, crop_top: int = 0, crop_bottom: int = 0, batch_size: int = 8,
                 augment: bool = False, **kwargs: Any) -> None:
        super().__init__(crop_top=crop_top, crop_bottom=crop_bottom, batch_size=batch_size, augment=augment, **kwargs)
        self.vgg_weights = vgg_weights
        self.standin = standin
        self.input_size = input_size
        self.pca_frames = pca_frames
        self.k_neighbours = k_neighbours
        self.score_stride = score_stride
        self.pca_batch = pca_batch

    @property
    def preprocessing(self) -> Preprocessing:
        """The base's crop, resized to `input_size` when one is given (else to `height` x `width`)."""
        height, width = (self.height, self.width) if self.input_size is None else parse_input_size(self.input_size)
        return Preprocessing(self.crop_top, self.crop_bottom, height, width)

    # -- labelling --------------------------------------------------------------------------------------
    @property
    def is_standin(self) -> bool:
        """True when the features are not VGG19 ImageNet features (a stand-in was chosen)."""
        return self.vgg_weights is None

    @property
    def display_name(self) -> str:
        """Name for tables and reports: 'DeepRoad' only with real VGG19 weights, else the stand-in's label."""
        if not self.is_standin:
            return "DeepRoad"
        return f"DeepRoad stand-in ({STANDINS.get(str(self.standin), str(self.standin))}, not ImageNet VGG19)"

    @property
    def label(self) -> str:
        """Longer description of the feature extractor, for info() and reports."""
        if not self.is_standin:
            return "DeepRoad: VGG19 ImageNet features (user-supplied weights)"
        return (f"DeepRoad STAND-IN: {STANDINS.get(str(self.standin), self.standin)} features instead of VGG19 "
                "ImageNet weights; not DeepRoad")

    def info(self) -> dict[str, Any]:
        details = super().info()
        details["display_name"] = self.display_name
        details["label"] = self.label
        details["standin"] = self.is_standin
        if self.is_standin:  # `monitor info` prints the kind line first: make the stand-in impossible to miss
            details["kind"] = f"deeproad [{self.label}]"
        return details

    # -- parameters and the feature extractor ------------------------------------------------------------
    def _check_params(self) -> None:
        super()._check_params()
        for name, low in (("pca_frames", N_COMPONENTS + 1), ("score_stride", 1), ("pca_batch", 2 * N_COMPONENTS)):
            if int(getattr(self, name)) < low:
                raise DataError(f"{name} must be >= {low}, got {getattr(self, name)}")
        if self.input_size is not None:
            parse_input_size(self.input_size)
        if self.k_neighbours is not None and int(self.k_neighbours) < 1:
            raise DataError(f"k_neighbours must be >= 1, got {self.k_neighbours}")
        self.check_source()

    def check_source(self) -> None:
        """Raise DataError unless exactly one of VGG19 weights or a documented stand-in is set (cheap: call it
        before loading data; `fit` calls it too)."""
        if self.vgg_weights is not None and self.standin is not None:
            raise DataError("give either VGG19 weights (--vgg-weights) or a stand-in (--deeproad-standin), not both")
        if self.vgg_weights is None and self.standin is None:
            options = ", ".join(f"{k!r} ({v})" for k, v in STANDINS.items())
            raise DataError(
                "DeepRoad needs VGG19 ImageNet weights: pass --vgg-weights PATH (Python: vgg_weights=PATH), a "
                "torchvision vgg19 state dict saved with torch.save(model.state_dict(), PATH); these machines "
                "cannot download it. To run without it, ask for a stand-in explicitly with --deeproad-standin NAME "
                f"(Python: standin=NAME); documented stand-ins: {options}. Stand-in results are labelled as such, "
                "never as DeepRoad.")
        if self.standin is not None and self.standin not in STANDINS:
            raise UnknownIdError("DeepRoad stand-in", str(self.standin), tuple(STANDINS))

    def _build_extractor(self) -> dict[str, Any]:
        """Build self.extractor_ from the weights file or the stand-in; return provenance for the summary."""
        net = VGG19Features()
        if self.vgg_weights is not None:
            weights = load_vgg19_weights(str(self.vgg_weights))
            net.features.load_state_dict(weights)
            source = {"features": "VGG19 ImageNet (user-supplied weights)", "vgg_weights": str(self.vgg_weights)}
        else:
            net.init_random(self.seed)
            source = {"features": f"STAND-IN: {STANDINS[self.standin]} (seed {self.seed}); not DeepRoad"}
        self.extractor_ = net.eval()
        source["weights_fingerprint"] = weights_fingerprint(net.features.state_dict())
        return source

    def _features(self, frames: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """VGG19 content + style vectors of prepared frames, batch by batch (float32, written into `out`)."""
        if out is None:
            out = np.empty((len(frames), feature_dim(*self.preprocessing.shape[:2])), dtype=np.float32)
        step = max(1, int(self.batch_size))
        for start in range(0, len(frames), step):
            batch = torch.from_numpy(np.ascontiguousarray(frames[start:start + step]))
            out[start:start + len(batch)] = self.extractor_(batch).numpy()
        return out

    def _project(self, frames: np.ndarray, idx: np.ndarray | None = None) -> np.ndarray:
        """3-D PCA coordinates of prepared frames[idx] (all when None), `pca_batch` frames at a time (no copy)."""
        idx = np.arange(len(frames)) if idx is None else np.asarray(idx)
        points = np.empty((len(idx), N_COMPONENTS), dtype=np.float64)
        comp, mean = self.components_, self.mean_
        for start in range(0, len(idx), int(self.pca_batch)):
            feats = torch.from_numpy(self._features(frames[idx[start:start + int(self.pca_batch)]]))
            points[start:start + len(feats)] = ((feats - mean) @ comp.T).double().numpy()
        return points

    # -- fit and score ---------------------------------------------------------------------------------------
    def _fit(self, frames: np.ndarray, groups: np.ndarray, progress: bool) -> dict[str, Any]:
        source = self._build_extractor()
        rng = np.random.default_rng(self.seed)
        n = min(int(self.pca_frames), len(frames))
        if n < N_COMPONENTS + 1:
            raise DataError(f"DeepRoad needs at least {N_COMPONENTS + 1} training frames for its PCA, got {n}")
        idx = np.sort(rng.choice(len(frames), size=n, replace=False))
        chunks = np.array_split(idx, math.ceil(n / int(self.pca_batch)))  # each >= 3 frames (n_components)
        dim = feature_dim(*self.preprocessing.shape[:2])
        buffer = np.empty((max(len(c) for c in chunks), dim), dtype=np.float32)
        pca = StreamingPCA(N_COMPONENTS)
        bar = tqdm(total=2 * n, desc="train deeproad", unit="frame", disable=not progress)
        t0 = time.perf_counter()
        for chunk in chunks:  # pass 1: streaming PCA
            feats = self._features(frames[chunk], buffer[:len(chunk)])
            pca.partial_fit(feats)
            bar.update(len(chunk))
        del buffer
        self.mean_ = pca.mean_.float()
        self.components_ = pca.components_
        self.explained_variance_ratio_ = pca.explained_variance_ratio_
        t1 = time.perf_counter()
        self.points_ = self._project(frames, idx)  # pass 2: the k-NN reference points
        bar.update(n)
        bar.close()
        k = int(self.k_neighbours) if self.k_neighbours else max(1, n // 6)
        self.k_ = min(k, n)
        self._build_index()
        return {
            **source, "display_name": self.display_name, "input_size": f"{self.preprocessing.width}x{self.preprocessing.height}",
            "feature_dim": dim, "pca_frames": n, "k_neighbours": self.k_, "score_stride": int(self.score_stride),
            "explained_variance_ratio": self.explained_variance_ratio_,
            "pca_seconds": t1 - t0, "projection_seconds": time.perf_counter() - t1,
        }

    def _build_index(self) -> None:
        self.index_ = NearestNeighbors(n_neighbors=self.k_, algorithm="kd_tree").fit(self.points_)

    def score_mask(self, groups: np.ndarray) -> np.ndarray:
        """True for the frames `score` scores: every score_stride-th frame of each run, from its first."""
        return stride_mask(groups, int(self.score_stride))

    def _distances(self, frames: np.ndarray, idx: np.ndarray) -> np.ndarray:
        dist, _ = self.index_.kneighbors(self._project(frames, idx), n_neighbors=self.k_)
        return dist.mean(axis=1)

    def _score(self, frames: np.ndarray, groups: np.ndarray) -> np.ndarray:
        out = np.full(len(frames), np.nan)
        scored = np.flatnonzero(self.score_mask(groups))
        if len(scored):
            out[scored] = self._distances(frames, scored)
        return out

    def score_selected(self, frames: np.ndarray, groups: np.ndarray | None = None) -> np.ndarray:
        """Distances of frames already selected by `score_mask` (each one scored, no stride applied again)."""
        self._check_fitted()
        frames = np.asarray(frames)
        return self._distances(frames, np.arange(len(frames))) if len(frames) else np.zeros(0)

    # -- persistence -------------------------------------------------------------------------------------
    def _state_dict(self) -> dict[str, Any]:
        return {
            "vgg": {k: v.clone() for k, v in self.extractor_.features.state_dict().items()},
            "pca_mean": self.mean_, "pca_components": self.components_,
            "explained_variance_ratio": list(self.explained_variance_ratio_),
            "points": torch.from_numpy(self.points_), "k": int(self.k_),
        }

    def _check_state(self, path: str | os.PathLike, state: dict[str, Any]) -> None:
        """VGG19 tensors, PCA of the feature length, k-NN points in the PCA space, 1 <= k <= points."""
        from selforacle.filecheck import FileContentError, check_tensors, meta_state_dict

        check_tensors(path, "state.vgg", state.get("vgg"), meta_state_dict(lambda: VGG19Features().features))
        dim = feature_dim(*self.preprocessing.shape[:2])
        points = state.get("points")
        n = points.shape[0] if isinstance(points, torch.Tensor) and points.ndim == 2 else 0
        arrays = {k: state.get(k) for k in ("pca_mean", "pca_components", "points")}
        shapes = {"pca_mean": torch.empty(dim, device="meta"), "points": torch.empty(n, N_COMPONENTS, device="meta"),
                  "pca_components": torch.empty(N_COMPONENTS, dim, device="meta")}
        check_tensors(path, "state", arrays, shapes)
        k = state.get("k")
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= max(n, 1) or n == 0:
            raise FileContentError(f"{path}: field 'state.k': {k!r:.40} must be an integer in [1, {n}] (points: {n})")
        ratios = state.get("explained_variance_ratio")
        if not isinstance(ratios, list | tuple) or not all(isinstance(v, int | float) for v in ratios):
            raise FileContentError(f"{path}: field 'state.explained_variance_ratio': must be a list of numbers")

    def _load_state_dict(self, state: dict[str, Any]) -> None:
        net = VGG19Features()
        net.features.load_state_dict(state["vgg"])
        self.extractor_ = net.eval()
        self.mean_ = state["pca_mean"].to(torch.float32)
        self.components_ = state["pca_components"].to(torch.float32)
        self.explained_variance_ratio_ = [float(v) for v in state["explained_variance_ratio"]]
        self.points_ = state["points"].to(torch.float64).numpy()
        self.k_ = int(state["k"])
        self._build_index()
