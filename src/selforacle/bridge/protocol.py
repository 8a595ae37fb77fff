"""The Udacity simulator's socket.io messages: validate and decode `telemetry`, encode `steer` (no I/O here).

The simulator sends every value as a string; the paper's modified build adds brake, currentWayPoint, lapNumber,
crash, tot_obes and tot_crashes. Replies carry strings too, which the simulator parses with ``float.Parse``, so
`encode_steer` formats finite decimals only: a NaN or infinity never leaves this module.
"""

from __future__ import annotations

import base64
import binascii
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from PIL import Image, UnidentifiedImageError

from selforacle.errors import DataError, SelfOracleError
from selforacle.jpeg import QUALITY, decode_jpeg, jpeg_bytes

#: Frame shape the simulator's centre camera sends (height, width, channels).
FRAME_SHAPE: tuple[int, int, int] = (160, 320, 3)
#: Largest base64 image accepted [characters]; a 160x320 JPEG is ~10-30 kB, so this only stops abuse.
MAX_IMAGE_CHARS = 2_000_000
#: Fields every data-carrying telemetry packet has.
REQUIRED_FIELDS: tuple[str, ...] = ("steering_angle", "throttle", "speed", "image")
#: Optional numeric fields: simulator name -> SelfOracle name. The first six come from the paper's modified
#: simulator; the rest are sent by the embedded simulator (`sim connect`) so its recordings are complete.
OPTIONAL_NUMBERS: dict[str, str] = {
    "brake": "brake", "currentWayPoint": "waypoint", "lapNumber": "lap", "crash": "crash",
    "tot_obes": "tot_obes", "tot_crashes": "tot_crashes",
    "time": "time_s", "cte": "cte", "intensity": "intensity", "daylight": "daylight",
}
#: Optional text fields (embedded simulator only).
OPTIONAL_TEXT: tuple[str, ...] = ("track", "condition", "direction")
#: Largest text field accepted [characters].
MAX_TEXT_CHARS = 64
#: Largest magnitude of a numeric field; larger values are malformed (1e200 mph would overflow the throttle rule).
MAX_MAGNITUDE = 1e6
#: Tighter bounds of some fields: simulator name -> largest magnitude.
FIELD_MAGNITUDE: dict[str, float] = {"steering_angle": 100.0, "throttle": 100.0, "speed": 1000.0, "brake": 100.0}


class BridgeError(SelfOracleError):
    """The drive server cannot listen, or cannot be reached, or stopped answering."""


class PacketError(DataError):
    """A telemetry packet that cannot be served (the reason is in the message); answered with `SAFE_STEER`."""


@dataclass(frozen=True)
class Telemetry:
    """One decoded telemetry packet.

    Attributes
    ----------
    image : uint8 (160, 320, 3) RGB centre-camera frame.
    steering, throttle, speed : what the simulator applied [-1, 1], [-1, 1], and its speed [mph].
    extra : the optional fields that were present, under SelfOracle names (see `OPTIONAL_NUMBERS`, `OPTIONAL_TEXT`).
    """

    image: np.ndarray
    steering: float
    throttle: float
    speed: float
    extra: dict[str, Any] = field(default_factory=dict)


def _number(data: Mapping[str, Any], key: str) -> float:
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, str | int | float):
        raise PacketError(f"field {key!r} must be a number as a string, got {type(value).__name__}")
    try:
        number = float(value.strip().replace(",", ".") if isinstance(value, str) else value)
    except (ValueError, OverflowError):
        raise PacketError(f"field {key!r} is not a number: {str(value)[:40]!r}") from None
    if not math.isfinite(number):
        raise PacketError(f"field {key!r} is not finite: {str(value)[:40]!r}")
    limit = FIELD_MAGNITUDE.get(key, MAX_MAGNITUDE)
    if abs(number) > limit:
        raise PacketError(f"field {key!r} is out of range: {str(value)[:40]!r} (magnitude at most {limit:g})")
    return number


def decode_image(text: Any, shape: tuple[int, int, int] = FRAME_SHAPE) -> np.ndarray:
    """Decode a base64 JPEG into an RGB uint8 array of `shape`; PacketError for anything else."""
    if not isinstance(text, str | bytes):
        raise PacketError(f"field 'image' must be a base64 string, got {type(text).__name__}")
    if len(text) > MAX_IMAGE_CHARS:
        raise PacketError(f"field 'image' is too long ({len(text)} characters, at most {MAX_IMAGE_CHARS})")
    try:
        raw = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError) as exc:
        raise PacketError(f"field 'image' is not valid base64: {exc}") from None
    if not raw.startswith(b"\xff\xd8"):
        raise PacketError("field 'image' is not a JPEG (no SOI marker)")
    try:
        with Image.open(io.BytesIO(raw), formats=("JPEG",)) as img:
            if (img.height, img.width) != shape[:2]:
                raise PacketError(f"image is {img.width}x{img.height}, expected {shape[1]}x{shape[0]}")
        frame = decode_jpeg(raw)  # the camera's and the recordings' decoder: the pixels a monitor scored offline
    except PacketError:
        raise
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError, Image.DecompressionBombError) as exc:
        raise PacketError(f"field 'image' is not a decodable JPEG: {exc}") from None
    if frame.shape != shape:
        raise PacketError(f"image has shape {frame.shape}, expected {shape}")
    return frame


def is_manual(data: Any) -> bool:
    """True for the packet of manual driving: no data (None or an empty object)."""
    return data is None or (isinstance(data, Mapping) and len(data) == 0)


def decode_telemetry(data: Any, shape: tuple[int, int, int] = FRAME_SHAPE) -> Telemetry:
    """Validate and decode one data-carrying telemetry packet; PacketError names the first problem found."""
    if not isinstance(data, Mapping):
        raise PacketError(f"telemetry must be an object, got {type(data).__name__}")
    missing = [k for k in REQUIRED_FIELDS if k not in data]
    if missing:
        raise PacketError(f"telemetry lacks field(s) {', '.join(missing)}")
    steering, throttle, speed = (_number(data, k) for k in ("steering_angle", "throttle", "speed"))
    extra: dict[str, Any] = {}
    for key, name in OPTIONAL_NUMBERS.items():
        if key in data and data[key] not in (None, ""):
            extra[name] = _number(data, key)
    for key in OPTIONAL_TEXT:
        value = data.get(key)
        if isinstance(value, str) and value and len(value) <= MAX_TEXT_CHARS and value.isprintable():
            extra[key] = value.replace(",", " ")
    return Telemetry(decode_image(data["image"], shape), steering, throttle, speed, extra)


def _finite(value: float, low: float, high: float) -> float:
    value = float(value)
    return min(high, max(low, value)) if math.isfinite(value) else 0.0


@dataclass(frozen=True)
class Command:
    """A reply to one telemetry packet: steering and throttle in [-1, 1] (negative throttle brakes), brake in
    [0, 1], the oracle's confidence (1 normal, 0 warning, -1 alarm) and loss (0 while undefined)."""

    steering: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0
    confidence: int = 1
    loss: float = 0.0


def wire_throttle(throttle: float, brake: float) -> float:
    """The throttle to send for (throttle >= 0, brake >= 0): -brake while braking, as the stock simulator brakes
    on a negative throttle (the modified one reads `brake` as well)."""
    return throttle if brake == 0.0 else -brake


#: The safe answer to a packet that cannot be served: steering 0, throttle 0.
SAFE_COMMAND = Command()


def encode_steer(command: Command, max_laps: int | None = None) -> dict[str, str]:
    """The `steer` payload: every value a finite decimal string (NaN/inf become 0, values are clipped)."""
    loss = float(command.loss)
    payload = {
        "steering_angle": f"{_finite(command.steering, -1.0, 1.0):.6f}",
        "throttle": f"{_finite(command.throttle, -1.0, 1.0):.6f}",
        "brake": f"{_finite(command.brake, 0.0, 1.0):.6f}",
        "confidence": str(int(command.confidence) if command.confidence in (-1, 0, 1) else 0),
        "loss": f"{loss:.8f}" if math.isfinite(loss) and 0 <= loss < 1e6 else "0",
    }
    if max_laps is not None:
        payload["max_laps"] = str(int(max_laps))
    return payload


def encode_image(frame: np.ndarray, quality: int = QUALITY) -> str:
    """Base64 JPEG of an RGB uint8 frame, as the simulator sends it (a camera frame's own bytes, not encoded
    twice)."""
    return base64.b64encode(jpeg_bytes(frame, quality)).decode("ascii")


def encode_telemetry(frame: np.ndarray, steering: float, throttle: float, speed: float,
                     **fields: Any) -> dict[str, str]:
    """A `telemetry` payload like the modified simulator's: every value a string, the image a base64 JPEG."""
    payload = {"steering_angle": f"{steering:.6f}", "throttle": f"{throttle:.6f}", "speed": f"{speed:.6f}",
               "image": encode_image(frame)}
    for key, value in fields.items():
        payload[key] = f"{value:.6f}" if isinstance(value, float) else str(value)
    return payload
