"""Log lines of a bridge flood: 1,000 packets with speed=1e200 (malformed), then 300 frames whose agent raises.

Run: PYTHONPATH=src python -m benchmarks.bridge_flood   (figures in docs/bridge.md, "Robustness")
"""

from __future__ import annotations

import io
import logging
import time

import numpy as np

from selforacle.bridge.protocol import encode_telemetry
from selforacle.bridge.server import Bridge


def main() -> None:
    buffer = io.StringIO()
    logger = logging.getLogger("selforacle.bridge")
    logger.addHandler(logging.StreamHandler(buffer))
    logger.setLevel(logging.INFO)
    good = encode_telemetry(np.zeros((160, 320, 3), np.uint8), 0.0, 0.1, 5.0)
    bad = dict(good, speed="1e200")
    bridge = Bridge(lambda frame, info: (0.25, 0.5 - info["speed"] * 0.01))
    start = time.perf_counter()
    for _ in range(1000):
        bridge.on_telemetry(bad)
    print(f"1000 speed=1e200 packets: {len(buffer.getvalue().splitlines())} log lines in "
          f"{time.perf_counter() - start:.2f} s; good packet -> {bridge.on_telemetry(good)[1]['steering_angle']}")
    buffer.truncate(0)
    buffer.seek(0)

    def failing(frame, info):
        raise OverflowError("math range error")

    bridge = Bridge(failing)
    start = time.perf_counter()
    for _ in range(300):
        bridge.on_telemetry(good)
    print(f"300 failing frames: {len(buffer.getvalue().splitlines())} log lines in {time.perf_counter() - start:.2f} s")


if __name__ == "__main__":
    main()
