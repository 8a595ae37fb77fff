"""Weather particles drawn on the rendered frame in NumPy: rain streaks (with a wet-lens smear) and snow flakes.

Drawing after readback is as fast as moving particles in 3-D on llvmpipe (see the Panda3D note) and keeps the
renderer simple. The number of particles in a frame is the emission rate times the time a particle stays in
view (`RAIN_VISIBLE_S`, `SNOW_VISIBLE_S`), so 100..10,000 rain particles/s give 10..1,000 streaks per frame.
Particles are drawn from a generator seeded by (seed, frame, camera): the same seed gives the same frames.
"""

from __future__ import annotations

import numpy as np

from selforacle.sim.conditions import Appearance, Environment

#: Seconds a rain drop / snow flake stays in view.
RAIN_VISIBLE_S = 0.1
SNOW_VISIBLE_S = 0.3


def _blend(img: np.ndarray, ys: np.ndarray, xs: np.ndarray, colour: np.ndarray, alpha: float) -> None:
    """Alpha-blend `colour` into the pixels (ys, xs) that fall inside the image (integer arithmetic)."""
    h, w = img.shape[:2]
    ok = (ys >= 0) & (ys < h) & (xs >= 0) & (xs < w)
    flat = img.reshape(-1, 3)
    idx = ys[ok] * w + xs[ok]
    a = int(round(alpha * 256))
    add = (np.asarray(colour, np.float32) * a).astype(np.uint32)
    flat[idx] = ((flat[idx].astype(np.uint32) * (256 - a) + add) >> 8).astype(np.uint8)


def rain(img: np.ndarray, env: Environment, look: Appearance, rng: np.random.Generator) -> np.ndarray:
    """Smear the frame like water on the lens and draw slanted streaks, more and brighter with intensity."""
    w = env.weather_intensity
    out = img
    if w > 0.05:  # out = (1 - k) img + k (mean of the pixel and its vertical neighbours)
        a = int(round(0.6 * w * 256))
        acc = img[:-2].astype(np.uint32)
        acc += img[1:-1]
        acc += img[2:]
        acc *= a
        acc += img[1:-1].astype(np.uint32) * (3 * (256 - a))
        out = img.copy()
        out[1:-1] = (acc // 768).astype(np.uint8)
    n = int(env.rate * RAIN_VISIBLE_S)
    if n <= 0:
        return out
    if out is img:
        out = img.copy()
    h, width = img.shape[:2]
    length = rng.integers(6, 20, n)
    y0 = rng.integers(-10, h, n)
    x0 = rng.integers(-20, width + 20, n)
    steps = np.arange(20)
    ys = y0[:, None] + steps[None, :]
    xs = x0[:, None] + (steps[None, :] * 0.25).astype(np.int64)
    keep = steps[None, :] < length[:, None]
    light = max(env.daylight, 0.6 * look.headlights, 0.25)
    colour = np.array([205.0, 210.0, 220.0], np.float32) * light
    _blend(out, ys[keep], xs[keep], colour, 0.45)
    return out


def snow(img: np.ndarray, env: Environment, look: Appearance, rng: np.random.Generator) -> np.ndarray:
    """Draw white flakes of 1-3 px, larger (nearer) ones fewer."""
    n = int(env.rate * SNOW_VISIBLE_S)
    if n <= 0:
        return img
    out = img.copy()
    h, w = img.shape[:2]
    size = rng.choice([1, 2, 3], n, p=[0.5, 0.35, 0.15])
    y0, x0 = rng.integers(0, h, n), rng.integers(0, w, n)
    light = max(env.daylight, 0.6 * look.headlights, 0.3)
    colour = np.array([245.0, 247.0, 252.0], np.float32) * light
    for s in (1, 2, 3):
        sel = size == s
        dy, dx = np.meshgrid(np.arange(s), np.arange(s), indexing="ij")
        ys = (y0[sel][:, None] + dy.ravel()[None, :]).ravel()
        xs = (x0[sel][:, None] + dx.ravel()[None, :]).ravel()
        _blend(out, ys, xs, colour, 0.85)
    return out


def apply_weather(img: np.ndarray, env: Environment, look: Appearance, seed: int, frame: int,
                  camera: int) -> np.ndarray:
    """Draw the particles of `env`'s weather on one camera frame (fog is drawn by the renderer)."""
    if env.weather not in ("rain", "snow"):
        return img
    rng = np.random.default_rng([seed, frame, camera])
    return rain(img, env, look, rng) if env.weather == "rain" else snow(img, env, look, rng)
