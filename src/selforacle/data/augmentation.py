"""Training augmentation as in the paper: on 60% of training images, flip, translate, shadow and brightness.

Flip and translate are geometric and change what steering the image calls for, so they are done here and report
the steering shift (negated on a flip, +0.002 per pixel of horizontal shift, as in the original code); shadow and
brightness come from albumentations. Scoring never augments.
"""

from __future__ import annotations

import albumentations as A
import cv2
import numpy as np

#: Steering change per pixel of horizontal translation (original implementation).
STEERING_PER_PIXEL = 0.002


class Augmenter:
    """Randomly augment a fraction `p` of images; deterministic for a given seed.

    Parameters
    ----------
    p : fraction of images augmented (paper: 0.6).
    max_shift : (x, y) maximal translation in pixels, relative to a 320-pixel-wide frame (scaled to the image).
    seed : seed of the augmenter's own random generator.
    """

    def __init__(self, p: float = 0.6, max_shift: tuple[float, float] = (100.0, 10.0), seed: int = 0) -> None:
        self.p = p
        self.max_shift = max_shift
        self.rng = np.random.default_rng(seed)
        self._photometric = A.Compose(
            [
                A.RandomShadow(shadow_roi=(0, 0, 1, 1), num_shadows_limit=(1, 1), shadow_dimension=4,
                               shadow_intensity_range=(0.3, 0.6), p=0.5),
                A.RandomBrightnessContrast(brightness_limit=(-0.3, 0.2), contrast_limit=(-0.1, 0.1), p=0.5),
            ],
            seed=int(self.rng.integers(2**31)),
        )

    def __call__(self, image: np.ndarray, steering: float = 0.0) -> tuple[np.ndarray, float]:
        """Augment one RGB uint8 image (with probability p); return (image, adjusted steering)."""
        if self.rng.random() >= self.p:
            return image, steering
        h, w = image.shape[:2]
        if self.rng.random() < 0.5:
            image = np.ascontiguousarray(image[:, ::-1])
            steering = -steering
        scale = w / 320.0
        dx = self.rng.uniform(-self.max_shift[0], self.max_shift[0]) * scale
        dy = self.rng.uniform(-self.max_shift[1], self.max_shift[1]) * scale
        matrix = np.float32([[1, 0, dx], [0, 1, dy]])
        image = cv2.warpAffine(image, matrix, (w, h), borderMode=cv2.BORDER_REFLECT)
        steering += dx / scale * STEERING_PER_PIXEL
        image = self._photometric(image=image)["image"]
        return image, steering

    def batch(self, images: np.ndarray) -> np.ndarray:
        """Augment a batch of images (steering ignored: reconstructors need none)."""
        return np.stack([self(img)[0] for img in images])
