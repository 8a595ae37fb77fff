"""Preprocessing of camera frames for the monitors: crop sky and hood, resize, scale to [0, 1].

Frames are kept as uint8 after crop and resize (4x smaller than float32) and scaled to [0, 1] only per batch,
so thousands of frames fit in memory; scoring never augments.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from selforacle.errors import DataError


@dataclass(frozen=True)
class Preprocessing:
    """Crop `crop_top` rows of sky and `crop_bottom` rows of hood, then resize to (height, width)."""

    crop_top: int = 60
    crop_bottom: int = 25
    height: int = 80
    width: int = 160

    @property
    def shape(self) -> tuple[int, int, int]:
        return (self.height, self.width, 3)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame (H, W, 3) -> cropped and resized uint8 frame (height, width, 3)."""
        if image.ndim != 3 or image.shape[2] != 3:
            raise DataError(f"expected an RGB frame of shape (H, W, 3), got {image.shape}")
        rows = image.shape[0] - self.crop_top - self.crop_bottom
        if rows <= 0:
            raise DataError(f"frame of height {image.shape[0]} is too small to crop {self.crop_top}+{self.crop_bottom} rows")
        cropped = image[self.crop_top: image.shape[0] - self.crop_bottom]
        if cropped.shape[:2] == (self.height, self.width):
            return np.ascontiguousarray(cropped, dtype=np.uint8)
        return cv2.resize(cropped, (self.width, self.height), interpolation=cv2.INTER_AREA)

    def to_dict(self) -> dict[str, int]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> Preprocessing:
        return cls(**{k: int(v) for k, v in data.items()})


def check_camera_frame(frame: np.ndarray) -> np.ndarray:
    """A raw camera frame as the monitors take it, an RGB uint8 array (H, W, 3) with pixels; DataError for
    anything else (a float frame, a grey 2-D array, an empty one), which would otherwise be scored as if valid."""
    f = np.asarray(frame)
    if f.dtype != np.uint8 or f.ndim != 3 or f.shape[2] != 3 or f.shape[0] == 0 or f.shape[1] == 0:
        raise DataError(f"expected an RGB uint8 camera frame of shape (H, W, 3), got {f.dtype} {f.shape}")
    return f


def check_prepared_frames(frames: np.ndarray, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A non-empty batch of prepared frames, (N, H, W, C) uint8 of the per-frame `shape` when given (the
    output of a monitor's `preprocess` stacked); DataError for anything else. Without `shape` (a monitor with
    its own `preprocess`) only a non-empty batch of arrays is required."""
    f = np.asarray(frames)
    if f.ndim < 2 or len(f) == 0:
        raise DataError(f"expected a non-empty batch of prepared frames (N, H, W, C), got {f.dtype} {f.shape}")
    if shape is not None and (f.dtype != np.uint8 or f.shape[1:] != tuple(shape)):
        raise DataError(f"expected prepared frames (N, {', '.join(map(str, shape))}) uint8 (the monitor's "
                        f"preprocess output), got {f.dtype} {f.shape}")
    return f


def to_unit_float(frames: np.ndarray) -> np.ndarray:
    """uint8 frames -> float32 in [0, 1]."""
    return frames.astype(np.float32) / 255.0
