"""The unexpected context generator: day/night cycle and weather whose intensity loops over time.

A condition is evaluated at a simulated time into an `Environment` (what the run records: daylight, intensity,
particle rate) and an `Appearance` (what the renderer draws: light, sky and fog colours, fog density, wetness,
snow cover, headlights). Both are plain numbers, so they are testable without Panda3D.

Stressors (`STRESSORS`) are conditions that leave the rendered image nominal and change the car instead, on the
weather's intensity schedule: `speed` makes the car cover up to `STRESSOR_MAX['speed']` more ground per second
than its speedometer (and so the driving models' throttle rule, trained at 30 mph) reads, and `delay` makes the
steering command reach the wheels up to `STRESSOR_MAX['delay']` seconds late (actuator latency).

Timing: weather and stressor intensity goes from its minimum (t = 0) to its maximum (t = period/2) and back (t = period),
``I(t) = lo + (hi - lo) (1 - cos(2 pi t / period)) / 2``. The day/night cycle starts at noon and passes sunset
(period/4), night (period/2) and sunrise (3 period/4); sun elevation is ``cos(2 pi t / period)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from selforacle.errors import UnknownIdError

#: The paper's eight conditions.
CONDITIONS: tuple[str, ...] = (
    "nominal", "daynight", "rain", "snow", "fog", "daynight+rain", "daynight+snow", "daynight+fog",
)
#: Conditions that leave the image nominal: the car's speed over the ground, the steering's latency.
STRESSORS: tuple[str, ...] = ("speed", "delay")
#: Each stressor at full intensity: `speed` the extra ground speed (1.0: twice the speedometer's), `delay` the
#: steering latency [s]. The one place of the stressors' parameters; benchmarks/results-stressors.md gives the
#: maxima tried and the misbehaviours each gave.
STRESSOR_MAX: dict[str, float] = {"speed": 1.0, "delay": 1.5}
#: What the report calls the stressors' group of runs (their images look nominal).
STRESSOR_GROUP = "no visual change"
#: Every condition the simulator runs: the paper's eight, then the stressors.
ALL_CONDITIONS: tuple[str, ...] = CONDITIONS + STRESSORS
#: Particle emission rates [particles/s] at minimum and maximum intensity (paper, section 5.3.1).
RATES: dict[str, tuple[float, float]] = {"rain": (100.0, 10000.0), "snow": (100.0, 800.0), "fog": (100.0, 2000.0)}
#: Exponential fog density [1/m] at minimum and maximum intensity, per weather ('none': light haze).
FOG_DENSITY: dict[str, tuple[float, float]] = {
    "none": (0.003, 0.003), "rain": (0.004, 0.06), "snow": (0.004, 0.07), "fog": (0.005, 0.15),
}
Colour = tuple[float, float, float]


def check_condition(name: str) -> str:
    """Return `name` if it is one of ALL_CONDITIONS (the paper's eight or a stressor), else UnknownIdError."""
    if name not in ALL_CONDITIONS:
        raise UnknownIdError("condition", name, ALL_CONDITIONS)
    return name


def is_stressor(name: str) -> bool:
    """True for a condition that leaves the image nominal (one of `STRESSORS`)."""
    return name in STRESSORS


def parse_condition(name: str) -> tuple[bool, str]:
    """Split a condition name into (day/night cycle on, weather: 'none', 'rain', 'snow' or 'fog'); a stressor has
    neither."""
    check_condition(name)
    parts = name.split("+")
    daynight = "daynight" in parts
    weather = next((p for p in parts if p in RATES), "none")
    return daynight, weather


@dataclass(frozen=True)
class Environment:
    """Context at one instant: daylight [0 night .. 1 day], weather, its intensity [0, 1] and rate [1/s], and a
    stressor's intensity [0, 1] (0 unless the condition is a stressor)."""

    condition: str
    time_s: float
    daylight: float
    sun_elevation: float
    weather: str
    weather_intensity: float
    rate: float
    stressor_intensity: float = 0.0

    @property
    def intensity(self) -> float:
        """The recorded intensity: weather or stressor intensity, or 1 - daylight for the plain day/night cycle."""
        if self.weather != "none":
            return self.weather_intensity
        if is_stressor(self.condition):
            return self.stressor_intensity
        if self.condition == "daynight":
            return 1.0 - self.daylight
        return 0.0

    @property
    def speed_factor(self) -> float:
        """Ground speed over the speedometer's reading: 1 + STRESSOR_MAX['speed'] x intensity under `speed`."""
        return 1.0 + STRESSOR_MAX["speed"] * self.stressor_intensity if self.condition == "speed" else 1.0

    @property
    def steering_delay_s(self) -> float:
        """How late the steering command reaches the wheels [s]: STRESSOR_MAX['delay'] x intensity under `delay`."""
        return STRESSOR_MAX["delay"] * self.stressor_intensity if self.condition == "delay" else 0.0


@dataclass(frozen=True)
class Appearance:
    """What the renderer needs: light colours, sky and fog, surface effects and headlights (all linear 0..1)."""

    ambient: Colour
    sun: Colour
    sun_elevation: float
    sky_zenith: Colour
    sky_horizon: Colour
    fog_colour: Colour
    fog_density: float
    wetness: float
    snow_cover: float
    headlights: float


def smoothstep(lo: float, hi: float, x: float) -> float:
    """Hermite step from 0 at `lo` to 1 at `hi`."""
    t = min(max((x - lo) / (hi - lo), 0.0), 1.0)
    return t * t * (3 - 2 * t)


def loop_intensity(t: float, period: float, lo: float = 0.0, hi: float = 1.0) -> float:
    """Intensity looping between `lo` (t = 0) and `hi` (t = period / 2)."""
    return lo + (hi - lo) * (1.0 - math.cos(2 * math.pi * t / period)) / 2.0


def environment_at(condition: str, t: float, *, period_s: float = 60.0, daynight_period_s: float = 60.0,
                   min_intensity: float = 0.0, max_intensity: float = 1.0) -> Environment:
    """Evaluate `condition` at simulated time `t` [s]."""
    daynight, weather = parse_condition(condition)
    elevation = math.cos(2 * math.pi * t / daynight_period_s) if daynight else 1.0
    daylight = smoothstep(-0.35, 0.35, elevation)
    intensity = loop_intensity(t, period_s, min_intensity, max_intensity) if weather != "none" else 0.0
    lo, hi = RATES.get(weather, (0.0, 0.0))
    rate = lo + (hi - lo) * intensity if weather != "none" else 0.0
    stress = loop_intensity(t, period_s, min_intensity, max_intensity) if is_stressor(condition) else 0.0
    return Environment(condition, t, daylight, elevation, weather, intensity, rate, stress)


def _mix(a: Colour, b: Colour, t: float) -> Colour:
    return (a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t)


def _scale(a: Colour, k: float) -> Colour:
    return (a[0] * k, a[1] * k, a[2] * k)


DAY_ZENITH, DAY_HORIZON = (0.30, 0.52, 0.86), (0.70, 0.80, 0.92)
DUSK_HORIZON = (0.95, 0.58, 0.32)
NIGHT_ZENITH, NIGHT_HORIZON = (0.005, 0.008, 0.025), (0.02, 0.03, 0.06)
WEATHER_GREY: dict[str, Colour] = {"rain": (0.50, 0.53, 0.58), "snow": (0.86, 0.88, 0.92), "fog": (0.78, 0.80, 0.82)}


def appearance(env: Environment) -> Appearance:
    """Turn an Environment into render parameters (a deterministic function of it)."""
    day = env.daylight
    dusk = math.exp(-((env.sun_elevation / 0.3) ** 2)) if env.condition.startswith("daynight") else 0.0
    w = env.weather_intensity if env.weather != "none" else 0.0
    overcast = {"rain": 0.45, "snow": 0.2, "fog": 0.3}.get(env.weather, 0.0) * w
    sun_strength = day * (1.0 - overcast * 1.6 if overcast < 0.6 else 0.04)
    sun = _mix((1.0, 0.97, 0.9), (1.0, 0.62, 0.35), dusk)
    sun = _scale(sun, max(sun_strength, 0.0) * 0.75)
    ambient = _mix((0.035, 0.04, 0.07), (0.42, 0.44, 0.48), day)
    ambient = _mix(ambient, _scale(ambient, 1.25), overcast)
    zenith = _mix(NIGHT_ZENITH, DAY_ZENITH, day)
    horizon = _mix(_mix(NIGHT_HORIZON, DAY_HORIZON, day), DUSK_HORIZON, dusk * 0.8)
    fog_colour = horizon
    if env.weather != "none":
        grey = _scale(WEATHER_GREY[env.weather], 0.06 + 0.94 * day)
        zenith = _mix(zenith, grey, min(1.0, 1.5 * w))
        horizon = _mix(horizon, grey, min(1.0, 2.0 * w))
        fog_colour = _mix(fog_colour, grey, min(1.0, 3.0 * w))
    lo, hi = FOG_DENSITY[env.weather]
    density = lo + (hi - lo) * w
    wetness = w if env.weather == "rain" else 0.0
    snow = 0.85 * w if env.weather == "snow" else 0.0
    headlights = smoothstep(0.65, 0.15, day) if env.condition.startswith("daynight") else 0.0
    return Appearance(ambient, sun, env.sun_elevation, zenith, horizon, fog_colour, density, wetness, snow, headlights)
