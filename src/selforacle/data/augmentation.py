"""Training augmentation as in the paper: on 60% of training images, flip, translate, shadow and brightness.

Flip and translate are geometric and change what steering the image calls for, so they report the steering
shift (negated on a flip, +0.002 per pixel of horizontal shift, as in the original code). Shadow and brightness
are photometric, in NumPy and Pillow (they replace albumentations' RandomShadow and RandomBrightnessContrast with
the same parameters; tests/test_augmentation.py checks the output statistics against the old ones). Scoring never
augments.
"""

from __future__ import annotations

import cv2
import numpy as np
from PIL import Image, ImageDraw

#: Steering change per pixel of horizontal translation (original implementation).
STEERING_PER_PIXEL = 0.002
#: Shadow: one random quadrilateral anywhere in the frame, darkened by an intensity in this range, half the time.
SHADOW_INTENSITY = (0.3, 0.6)
#: Brightness: shift by a fraction of 255 and contrast factor 1 + c, half the time.
BRIGHTNESS_LIMIT = (-0.3, 0.2)
CONTRAST_LIMIT = (-0.1, 0.1)


def add_shadow(image: np.ndarray, rng: np.random.Generator, p: float = 0.5) -> np.ndarray:
    """With probability p, darken a random quadrilateral (4 random vertices) by a factor 1 - U(0.3, 0.6)."""
    if rng.random() >= p:
        return image
    h, w = image.shape[:2]
    vertices = np.stack([rng.integers(0, w, 4), rng.integers(0, h, 4)], axis=1)
    mask = Image.new("L", (w, h), 0)
    ImageDraw.Draw(mask).polygon([tuple(int(c) for c in v) for v in vertices], fill=1)
    inside = np.asarray(mask, dtype=bool)
    darkness = 1.0 - rng.uniform(*SHADOW_INTENSITY)
    out = image.copy()
    out[inside] = np.clip(out[inside] * darkness, 0, 255).astype(np.uint8)
    return out


def adjust_brightness(image: np.ndarray, rng: np.random.Generator, p: float = 0.5) -> np.ndarray:
    """With probability p, x -> clip(alpha * x + beta * 255): contrast alpha = 1 + U(-0.1, 0.1), beta = U(-0.3, 0.2)."""
    if rng.random() >= p:
        return image
    alpha = 1.0 + rng.uniform(*CONTRAST_LIMIT)
    beta = rng.uniform(*BRIGHTNESS_LIMIT) * 255.0
    return np.clip(np.rint(image * alpha + beta), 0, 255).astype(np.uint8)


def translate(image: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """Shift an image by (dx, dy) pixels, bilinear, reflecting at the border (BORDER_REFLECT).

    OpenCV's warpAffine: about 10 times faster than scipy.ndimage.shift, which made monitor training 3 times
    slower (benchmarks/results.md).
    """
    h, w = image.shape[:2]
    shift = np.float32([[1.0, 0.0, dx], [0.0, 1.0, dy]])
    return cv2.warpAffine(np.ascontiguousarray(image), shift, (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


class Augmenter:
    """Randomly augment a fraction `p` of images; deterministic for a given seed.

    Parameters
    ----------
    p : fraction of images augmented (paper: 0.6).
    max_shift : (x, y) maximal translation in pixels, relative to a 320-pixel-wide frame (scaled to the image).
    seed : seed of the augmenter's own random generator.
    photometric : also cast shadows and shift brightness (the paper's); False keeps the geometric flip and shift.
    """

    def __init__(self, p: float = 0.6, max_shift: tuple[float, float] = (100.0, 10.0), seed: int = 0,
                 photometric: bool = True) -> None:
        self.p = p
        self.max_shift = max_shift
        self.rng = np.random.default_rng(seed)
        self.photometric = photometric

    def __call__(self, image: np.ndarray, steering: float = 0.0) -> tuple[np.ndarray, float]:
        """Augment one RGB uint8 image (with probability p); return (image, adjusted steering)."""
        if self.rng.random() >= self.p:
            return image, steering
        w = image.shape[1]
        if self.rng.random() < 0.5:
            image = np.ascontiguousarray(image[:, ::-1])
            steering = -steering
        scale = w / 320.0
        dx = self.rng.uniform(-self.max_shift[0], self.max_shift[0]) * scale
        dy = self.rng.uniform(-self.max_shift[1], self.max_shift[1]) * scale
        image = translate(image, dx, dy)
        steering += dx / scale * STEERING_PER_PIXEL
        if self.photometric:
            image = adjust_brightness(add_shadow(image, self.rng), self.rng)
        return image, steering

    def batch(self, images: np.ndarray) -> np.ndarray:
        """Augment a batch of images (steering ignored: reconstructors need none)."""
        return np.stack([self(img)[0] for img in images])
