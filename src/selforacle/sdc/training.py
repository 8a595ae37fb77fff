"""Training of the driving models from Udacity-format recordings (`sim collect` output or the real simulator's).

What is trained on (paper, section 5.2, and the original code):
- the centre camera, and optionally the left/right cameras with a steering correction (+-0.2 by default);
- augmentation (flip, translate with steering shift, shadow, brightness: `selforacle.data.augmentation`) on
  `augment_p` = 60% of training samples; validation samples are never augmented;
- a validation split by blocks of consecutive frames (so near-identical neighbours do not leak across), early
  stopping on the validation loss (the best weights are kept), Adam (lr 1e-4), MSE, all seeded.
Chauffeur trains on windows of `sequence_length` consecutive frames of one camera, with the same augmentation
applied to the whole window and the loss taken at every step, so each frame is a target once per window.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from selforacle.data.augmentation import Augmenter
from selforacle.data.recordings import load_frames, read_recording
from selforacle.errors import DataError
from selforacle.runtimes import channels_last
from selforacle.sdc.model_input import DrivingPreprocessing, rgb_to_yuv, to_tensor_layout
from selforacle.sdc.models import build_model, check_model_name, count_parameters
from selforacle.sdc.weights import save_model

#: Default hyperparameters of each model (kept small: the models must train in minutes on a CPU).
DEFAULT_EPOCHS: dict[str, int] = {"dave2": 12, "epoch": 8, "chauffeur": 8}


@dataclass
class TrainingConfig:
    """Training hyperparameters; `samples_per_epoch` (None = all) bounds the cost of an epoch on a CPU.

    `balance` draws each epoch's samples with replacement, weighted 1/sqrt(count) of their steering bin
    (`balance_bin` wide), so the rare sharp bends are seen more often than the many straight frames; the
    validation MSE is weighted the same way, so early stopping judges what the sampling optimises.
    """

    epochs: int = 10
    batch_size: int = 64
    learning_rate: float = 1e-4
    validation_split: float = 0.2
    validation_block: int = 100
    patience: int = 3
    side_cameras: bool = True
    steering_correction: float = 0.2
    augment_p: float = 0.6
    samples_per_epoch: int | None = None
    max_val_samples: int | None = 1000
    balance: bool = True
    balance_bin: float = 0.05
    subsample: int = 1
    seed: int = 0
    threads: int | None = None
    progress: bool = True


@dataclass
class DrivingData:
    """Cropped RGB frames (N, 66, 200, 3) uint8 with steering, recording index, frame position and camera."""

    images: np.ndarray
    steering: np.ndarray
    run: np.ndarray
    position: np.ndarray
    camera: np.ndarray  # 0 centre, 1 left, 2 right
    sources: list[str] = field(default_factory=list)


def load_driving_data(dirs: Sequence[str | os.PathLike], preprocessing: DrivingPreprocessing, *,
                      side_cameras: bool = True, steering_correction: float = 0.2, subsample: int = 1) -> DrivingData:
    """Decode and crop the frames of every recording (centre, plus left/right with +-correction if present)."""
    images, steering, run, position, camera = [], [], [], [], []
    if not dirs:
        raise DataError("no recording folders given")
    for r, d in enumerate(dirs):
        rec = read_recording(d)
        rows = range(0, len(rec), max(1, subsample))
        cams = [("center", 0, 0.0)]
        if side_cameras:
            cams += [("left", 1, steering_correction), ("right", 2, -steering_correction)]
        for cam, cam_id, shift in cams:
            wanted = [i for i in rows if rec.log[f"{cam}_path"].iloc[i] is not None] if cam != "center" else list(rows)
            if not wanted:
                continue
            frames, kept, _ = load_frames(rec, camera=cam, transform=preprocessing.crop_rgb, rows=wanted,
                                          skip_bad=cam != "center")
            images.append(frames)
            steering.append(rec.log["steering"].to_numpy(dtype=np.float32)[kept] + np.float32(shift))
            run.append(np.full(len(kept), r, dtype=np.int64))
            position.append(kept // max(1, subsample))
            camera.append(np.full(len(kept), cam_id, dtype=np.int64))
    return DrivingData(np.concatenate(images), np.concatenate(steering).astype(np.float32), np.concatenate(run),
                       np.concatenate(position).astype(np.int64), np.concatenate(camera), [str(d) for d in dirs])


def _windows(data: DrivingData, length: int) -> np.ndarray:
    """(M, length) indices into `data` of runs of `length` consecutive frames of one camera of one recording."""
    order = np.lexsort((data.position, data.camera, data.run))
    run, cam, pos = data.run[order], data.camera[order], data.position[order]
    out = []
    for end in range(length - 1, len(order)):
        start = end - length + 1
        if run[start] == run[end] and cam[start] == cam[end] and pos[end] - pos[start] == length - 1:
            out.append(order[start:end + 1])
    if not out:
        raise DataError(f"no {length} consecutive frames in the training data (recordings too short?)")
    return np.stack(out)


def _split(data: DrivingData, samples: np.ndarray, cfg: TrainingConfig, rng: np.random.Generator
           ) -> tuple[np.ndarray, np.ndarray]:
    """Split sample rows (ending frame decides) into train / validation by blocks of consecutive frames."""
    last = samples[:, -1]
    block = data.run[last] * 1_000_000 + data.position[last] // cfg.validation_block
    blocks = np.unique(block)
    n_val = int(round(len(blocks) * cfg.validation_split))
    if cfg.validation_split > 0 and len(blocks) > 1:
        n_val = min(max(n_val, 1), len(blocks) - 1)
    val_blocks = rng.choice(blocks, size=n_val, replace=False) if n_val else np.array([], dtype=blocks.dtype)
    is_val = np.isin(block, val_blocks)
    # validation measures the centre camera only (what the car will drive with)
    val = samples[is_val & (data.camera[last] == 0)]
    if cfg.max_val_samples and len(val) > cfg.max_val_samples:  # evenly spaced: bounds the cost per epoch
        val = val[np.linspace(0, len(val) - 1, cfg.max_val_samples).round().astype(np.int64)]
    return samples[~is_val], val


def balance_weights(targets: np.ndarray, bin_width: float) -> np.ndarray:
    """Per-sample weights 1/sqrt(count of the sample's steering bin), normalised to mean 1."""
    if len(targets) == 0:
        return np.ones(0)
    bins = np.floor(targets / bin_width).astype(np.int64)
    _, inverse, counts = np.unique(bins, return_inverse=True, return_counts=True)
    weights = 1.0 / np.sqrt(counts[inverse].astype(np.float64))
    return weights / weights.mean()


def _batch(data: DrivingData, rows: np.ndarray, augment_p: float, rng: np.random.Generator
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Samples (B, T) -> YUV tensors (B, T, 3, H, W) and steering (B, T), augmenting each window alike."""
    b, t = rows.shape
    images = np.empty((b, t, *data.images.shape[1:]), dtype=np.uint8)
    steer = np.empty((b, t), dtype=np.float32)
    for i, window in enumerate(rows):
        seed = int(rng.integers(2**31)) if augment_p > 0 else None
        for j, k in enumerate(window):
            image, s = data.images[k], float(data.steering[k])
            if seed is not None:  # a fresh augmenter with one seed per window: the same change to every frame
                image, s = Augmenter(p=augment_p, seed=seed)(image, s)
            images[i, j] = rgb_to_yuv(image)
            steer[i, j] = s
    x = torch.from_numpy(to_tensor_layout(images.reshape(b * t, *images.shape[2:]))).reshape(b, t, 3, *images.shape[2:4])
    return x, torch.from_numpy(np.clip(steer, -1.0, 1.0))


def _predict(model: nn.Module, x: torch.Tensor, sequence: bool) -> torch.Tensor:
    return model(x) if sequence else model(x[:, 0]).unsqueeze(1)


def _evaluate(model: nn.Module, data: DrivingData, rows: np.ndarray, cfg: TrainingConfig, sequence: bool,
              weights: np.ndarray) -> float:
    """Weighted MSE of the last step of each validation sample."""
    if len(rows) == 0:
        return float("nan")
    model.eval()
    total = 0.0
    with torch.inference_mode():
        for start in range(0, len(rows), cfg.batch_size):
            x, y = _batch(data, rows[start:start + cfg.batch_size], 0.0, np.random.default_rng(0))
            pred = _predict(model, x, sequence)
            w = torch.from_numpy(weights[start:start + cfg.batch_size]).float()
            total += float((w * (pred[:, -1] - y[:, -1]) ** 2).sum())
    return total / float(weights.sum())


def train_model(name: str, data: DrivingData, cfg: TrainingConfig, **model_params: Any
                ) -> tuple[nn.Module, dict[str, Any]]:
    """Train model `name` on `data`; returns (best model in eval mode, training summary with loss history).

    The seed applies to this training only: the caller's torch random state is restored afterwards."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        return _train_seeded(name, data, cfg, **model_params)


def _train_seeded(name: str, data: DrivingData, cfg: TrainingConfig, **model_params: Any
                  ) -> tuple[nn.Module, dict[str, Any]]:
    check_model_name(name)
    rng = np.random.default_rng(cfg.seed)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    model = build_model(name, **model_params)
    length = int(getattr(model, "sequence_length", 1))
    sequence = name == "chauffeur"
    samples = _windows(data, length) if sequence else np.arange(len(data.steering))[:, None]
    train_rows, val_rows = _split(data, samples, cfg, rng)
    if len(train_rows) == 0:
        raise DataError("no training samples left after the validation split")
    optimiser = torch.optim.Adam(model.parameters(), lr=cfg.learning_rate)
    history: list[dict[str, float]] = []
    best, best_state, bad_epochs = math.inf, None, 0
    per_epoch = min(cfg.samples_per_epoch or len(train_rows), len(train_rows))
    steer = np.clip(data.steering, -1.0, 1.0)
    if cfg.balance:
        train_p = balance_weights(steer[train_rows[:, -1]], cfg.balance_bin)
        train_p = train_p / train_p.sum()
        val_w = balance_weights(steer[val_rows[:, -1]], cfg.balance_bin)
    else:
        train_p, val_w = None, np.ones(len(val_rows))
    started = time.perf_counter()
    with channels_last(model):
        for epoch in range(1, cfg.epochs + 1):
            model.train()
            if train_p is None:
                chosen = train_rows[rng.permutation(len(train_rows))[:per_epoch]]
            else:
                chosen = train_rows[rng.choice(len(train_rows), size=per_epoch, replace=True, p=train_p)]
            total, seen = 0.0, 0
            batches = range(0, len(chosen), cfg.batch_size)
            bar = tqdm(batches, desc=f"{name} epoch {epoch}/{cfg.epochs}", unit="batch", disable=not cfg.progress,
                       leave=False)
            for start in bar:
                x, y = _batch(data, chosen[start:start + cfg.batch_size], cfg.augment_p, rng)
                loss = nn.functional.mse_loss(_predict(model, x, sequence), y)
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                total += loss.item() * len(y)
                seen += len(y)
                bar.set_postfix(loss=f"{total / seen:.4f}")
            val = _evaluate(model, data, val_rows, cfg, sequence, val_w)
            history.append({"epoch": epoch, "train_loss": total / seen, "val_loss": val})
            if cfg.progress:
                tqdm.write(f"{name} epoch {epoch}: train {total / seen:.4f}  val {val:.4f}")
            score = val if math.isfinite(val) else total / seen
            if score < best - 1e-6:
                best, bad_epochs = score, 0
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            else:
                bad_epochs += 1
                if bad_epochs >= cfg.patience:
                    break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.eval()
    summary = {
        "config": {k: v for k, v in asdict(cfg).items() if k != "progress"},
        "history": history, "best_val_loss": best, "epochs_run": len(history),
        "train_samples": int(len(train_rows)), "val_samples": int(len(val_rows)),
        "frames": int(len(data.steering)), "recordings": [Path(s).name for s in data.sources],
        "parameters": count_parameters(model), "seconds": round(time.perf_counter() - started, 1),
        "torch_threads": torch.get_num_threads(),
    }
    return model, summary


def train_and_save(name: str, dirs: Sequence[str | os.PathLike], out: str | os.PathLike, cfg: TrainingConfig,
                   **model_params: Any) -> dict[str, Any]:
    """Load the recordings, train model `name`, write it to `out`; returns the training summary."""
    check_model_name(name)
    prep = DrivingPreprocessing()
    loading = time.perf_counter()
    data = load_driving_data(dirs, prep, side_cameras=cfg.side_cameras, steering_correction=cfg.steering_correction,
                             subsample=cfg.subsample)
    load_s = time.perf_counter() - loading
    model, summary = train_model(name, data, cfg, **model_params)
    summary["load_seconds"] = round(load_s, 1)
    save_model(out, name, model, preprocessing=prep, training=summary)
    return summary
