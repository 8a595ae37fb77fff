"""Synthetic road frames and corruptions, for tests, the monitor demo and benchmarks (no data download needed).

`road_frames` draws 160x320 RGB frames of a road that curves left and right over time (sky, grass, asphalt,
edge and lane markings); the corruptions mimic unexpected conditions: night (darkening), fog (contrast loss
towards grey), snow-like speckle and heavy noise.
"""

from __future__ import annotations

import numpy as np

from selforacle.data.recordings import RecordingWriter


def road_frames(n: int, *, height: int = 160, width: int = 320, seed: int = 0) -> np.ndarray:
    """n frames (n, height, width, 3) uint8 of a road seen from the car, smoothly changing with time."""
    rng = np.random.default_rng(seed)
    rows = np.arange(height)[:, None]
    cols = np.arange(width)[None, :]
    horizon = int(height * 0.4)
    depth = np.clip((rows - horizon) / (height - horizon), 0, 1)  # 0 at horizon, 1 at bottom
    grass_tex = rng.normal(0, 6, (height, width))
    phase = rng.uniform(0, 2 * np.pi)
    out = np.empty((n, height, width, 3), dtype=np.uint8)
    for i in range(n):
        curve = 60 * np.sin(phase + i / 25.0)
        centre = width / 2 + curve * (1 - depth) ** 2
        half = 12 + depth * 140
        dist = np.abs(cols - centre)
        img = np.empty((height, width, 3), dtype=np.float64)
        sky = np.array([120, 170, 230]) + (rows / horizon)[..., None] * np.array([40, 30, 10])
        img[:] = np.broadcast_to(sky, (height, width, 3))
        ground = rows >= horizon
        grass = np.stack([60 + grass_tex, 120 + grass_tex, 50 + grass_tex / 2], axis=-1)
        road = np.full((height, width, 3), 95.0) + grass_tex[..., None] / 3
        on_road = dist <= half
        edge = (dist > half * 0.92) & on_road
        dashes = ((rows + 3 * i) // 8) % 2 == 0
        lane = (dist < np.maximum(1.0, half * 0.03)) & dashes
        img = np.where((ground & ~on_road)[..., None], grass, img)
        img = np.where((ground & on_road)[..., None], road, img)
        img = np.where((ground & (edge | lane))[..., None], 235.0, img)
        img += rng.normal(0, 2, img.shape)
        out[i] = np.clip(img, 0, 255).astype(np.uint8)
    return out


def darken(frames: np.ndarray, factor: float = 0.25) -> np.ndarray:
    """Night: scale brightness down."""
    return np.clip(frames.astype(np.float32) * factor, 0, 255).astype(np.uint8)


def dusk(frames: np.ndarray, intensity: float = 0.5, night: float = 0.3) -> np.ndarray:
    """Dusk: `intensity` of the way from day (x1) to night (x`night`, as `darken` in the benchmarks), with the warm
    cast of the simulator's dusk sun (R, G, B x 1, 0.62, 0.35) mixed in at half the intensity."""
    brightness = 1.0 - (1.0 - night) * intensity
    warm = 1.0 - 0.5 * intensity * (1.0 - np.array([1.0, 0.62, 0.35], dtype=np.float32))
    return np.clip(frames.astype(np.float32) * (brightness * warm), 0, 255).astype(np.uint8)


def rain(frames: np.ndarray, intensity: float = 0.5, seed: int = 0) -> np.ndarray:
    """Rain as the simulator draws it at `intensity` (wet-lens smear and streaks, `selforacle.sim.effects.rain`)."""
    from selforacle.sim.conditions import RATES, Environment, appearance
    from selforacle.sim.effects import rain as draw_rain

    lo, hi = RATES["rain"]
    env = Environment("rain", 0.0, 1.0, 1.0, "rain", intensity, lo + (hi - lo) * intensity)
    look = appearance(env)
    return np.stack([draw_rain(f, env, look, np.random.default_rng([seed, i])) for i, f in enumerate(frames)])


def fog(frames: np.ndarray, strength: float = 0.6, grey: float = 200.0) -> np.ndarray:
    """Fog: blend towards a light grey (contrast loss)."""
    return np.clip(frames.astype(np.float32) * (1 - strength) + grey * strength, 0, 255).astype(np.uint8)


def snow(frames: np.ndarray, density: float = 0.08, seed: int = 0) -> np.ndarray:
    """Snow-like speckle: a fraction `density` of pixels turned white (flakes) plus a slight whitening."""
    rng = np.random.default_rng(seed)
    out = fog(frames, strength=0.15, grey=245.0)
    flakes = rng.random(frames.shape[:3]) < density
    out[flakes] = 250
    return out


def noise(frames: np.ndarray, sigma: float = 60.0, seed: int = 0) -> np.ndarray:
    """Heavy Gaussian noise."""
    rng = np.random.default_rng(seed)
    return np.clip(frames.astype(np.float32) + rng.normal(0, sigma, frames.shape), 0, 255).astype(np.uint8)


CORRUPTIONS = {"night": darken, "fog": fog, "snow": snow, "noise": noise}


def write_recording(root, frames: np.ndarray, misbehaviour: np.ndarray | None = None) -> None:
    """Write frames as a Udacity-format recording (steering 0), with a misbehaviour column when given."""
    extra = ("frame", "misbehaviour") if misbehaviour is not None else ("frame",)
    with RecordingWriter(root, extra) as writer:
        for i, frame in enumerate(frames):
            fields = {"steering": 0.0, "throttle": 0.0, "brake": 0.0, "speed": 0.0, "frame": i}
            if misbehaviour is not None:
                fields["misbehaviour"] = int(misbehaviour[i])
            writer.write(frame, **fields)
