"""Input of the driving models: crop sky and hood of a 160x320 RGB frame, resize to 66x200, convert to YUV.

As in the paper (and NVIDIA's DAVE-2 paper) the models see 66x200 YUV crops. Training keeps the *RGB* crops
(uint8, 40 kB each) so that augmentation (shadow, brightness) works in RGB, and converts to YUV per batch;
driving converts each frame at once. The network itself scales pixels to [-1, 1] (x / 127.5 - 1).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from selforacle.data.preprocessing import Preprocessing


@dataclass(frozen=True)
class DrivingPreprocessing(Preprocessing):
    """The monitors' crop and resize (`selforacle.data.preprocessing.Preprocessing`) to 66x200, then YUV."""

    height: int = 66
    width: int = 200

    def crop_rgb(self, image: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame (H, W, 3) -> cropped, resized RGB uint8 (height, width, 3)."""
        return Preprocessing.__call__(self, image)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        """One RGB uint8 frame -> the model's YUV uint8 input (height, width, 3)."""
        return rgb_to_yuv(self.crop_rgb(image))

    def to_dict(self) -> dict[str, int | str]:
        return {**asdict(self), "colour": "yuv"}

    @classmethod
    def from_dict(cls, data: dict) -> DrivingPreprocessing:
        return cls(**{k: int(v) for k, v in data.items() if k in ("crop_top", "crop_bottom", "height", "width")})


def rgb_to_yuv(image: np.ndarray) -> np.ndarray:
    """RGB uint8 image -> YUV uint8 image (OpenCV's conversion, as the original code used)."""
    return cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2YUV)


def to_tensor_layout(frames: np.ndarray) -> np.ndarray:
    """(N, H, W, 3) or (H, W, 3) uint8 -> float32 channels-first, unscaled (the models scale to [-1, 1])."""
    if frames.ndim == 3:
        return np.ascontiguousarray(frames.transpose(2, 0, 1), dtype=np.float32)
    return np.ascontiguousarray(frames.transpose(0, 3, 1, 2), dtype=np.float32)
