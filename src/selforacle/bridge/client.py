"""The simulator's side of the protocol: a python-socketio 4.x client, and the embedded simulator driven through it.

`UdacityClient` behaves like the Udacity simulator on the wire (send `telemetry`, wait for `steer` or `manual`)
and times each round trip. `drive_simulator` makes the embedded simulator (`selforacle.sim.Simulator`) the
client of a drive server: render a frame, send it with the modified simulator's fields, apply the reply, for
`laps` laps or `max_seconds` simulated seconds. The client uses real threads, not eventlet.
"""

from __future__ import annotations

import math
import queue
import threading
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any

from selforacle.bridge.protocol import BridgeError, encode_telemetry

__all__ = ["BridgeError", "ConnectSummary", "UdacityClient", "drive_simulator", "parse_steer", "sim_telemetry"]


def _socketio() -> Any:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # eventlet's deprecation notice, printed when socketio imports it
        import socketio
    return socketio


class UdacityClient:
    """A socket.io 4.x client that speaks like the Udacity simulator: one reply per `telemetry` packet.

    Parameters
    ----------
    url : the drive server, e.g. ``http://127.0.0.1:4567``.
    transports : Engine.IO transports ('websocket', 'polling'); default websocket only, as the simulator.
    """

    def __init__(self, url: str, *, transports: tuple[str, ...] = ("websocket",)) -> None:
        socketio = _socketio()
        self.url = url
        self.transports = list(transports)
        self._sio = socketio.Client(reconnection=False, logger=False, engineio_logger=False)
        self._replies: queue.Queue[tuple[str, Any, float]] = queue.Queue()
        self._stats: queue.Queue[Any] = queue.Queue()
        self.rtt_seconds: list[float] = []
        for event in ("steer", "manual"):
            self._sio.on(event, self._handler(event))
        self._sio.on("stats", self._stats.put)

    def _handler(self, event: str) -> Any:
        def handle(data: Any = None) -> None:
            self._replies.put((event, data, time.perf_counter()))

        return handle

    def connect(self, timeout: float = 10.0) -> dict[str, Any]:
        """Connect and return the server's first `steer` (zeros); BridgeError if none comes within `timeout` s."""
        socketio = _socketio()
        try:
            self._sio.connect(self.url, transports=self.transports)
        except socketio.exceptions.ConnectionError as exc:
            raise BridgeError(f"cannot connect to the drive server at {self.url}: {exc}") from None
        event, data = self._next(timeout)
        if event != "steer":
            raise BridgeError(f"expected a first 'steer' from {self.url}, got {event!r}")
        return data

    def _next(self, timeout: float) -> tuple[str, Any]:
        try:
            event, data, _ = self._replies.get(timeout=timeout)
        except queue.Empty:
            raise BridgeError(f"no reply from the drive server at {self.url} within {timeout:g} s") from None
        return event, data

    def request(self, payload: Any, timeout: float = 5.0) -> tuple[str, Any]:
        """Send one `telemetry` packet and wait for its reply: (event, data); the round trip joins `rtt_seconds`."""
        start = time.perf_counter()
        self._sio.emit("telemetry", payload)
        try:
            event, data, arrived = self._replies.get(timeout=timeout)
        except queue.Empty:
            raise BridgeError(f"no reply from the drive server at {self.url} within {timeout:g} s") from None
        self.rtt_seconds.append(arrived - start)
        return event, data

    def server_stats(self, timeout: float = 5.0) -> dict[str, Any]:
        """The server's counters and own time per frame (its `stats` event)."""
        self._sio.emit("stats", {})
        try:
            return self._stats.get(timeout=timeout)
        except queue.Empty:
            raise BridgeError(f"no stats from {self.url} within {timeout:g} s") from None

    def close(self) -> None:
        """Disconnect (safe to call twice).

        python-engineio 3.x closes the websocket while its write thread may still be sending the goodbye
        packets, which then dies with BrokenPipeError after every reply was received: that one harmless error
        of that one thread is silenced while it ends (at most 2 s); any other thread error is reported as usual.
        """
        if not self._sio.connected:
            return
        writer = getattr(self._sio.eio, "write_loop_task", None)
        previous = threading.excepthook

        def hook(args: Any) -> None:
            if args.thread is writer and issubclass(args.exc_type, BrokenPipeError | ConnectionResetError):
                return
            previous(args)

        threading.excepthook = hook
        try:
            self._sio.disconnect()
            if isinstance(writer, threading.Thread):
                writer.join(2.0)
        finally:
            threading.excepthook = previous

    def __enter__(self) -> UdacityClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def sim_telemetry(frame: Any, tel: dict[str, Any]) -> dict[str, str]:
    """The modified simulator's `telemetry` for one embedded-simulator frame (plus track, condition, cte...)."""
    return encode_telemetry(
        frame, float(tel["steering"]), float(tel["throttle"]), float(tel["speed"]), brake=float(tel["brake"]),
        currentWayPoint=int(tel["s"]), lapNumber=int(tel["lap"]), crash=int(tel["crashed"]),
        tot_obes=int(tel["obes"]), tot_crashes=int(tel["crashes"]), time=float(tel["time_s"]),
        cte=float(tel["cte"]), intensity=float(tel["intensity"]), daylight=float(tel["daylight"]),
        track=tel["track"], condition=tel["condition"], direction=tel["direction"])


def parse_steer(data: Any) -> tuple[float, float, float]:
    """(steering, throttle, brake) from a `steer` payload; anything unparsable or non-finite counts as 0."""
    fields = data if isinstance(data, dict) else {}
    out = []
    for key in ("steering_angle", "throttle", "brake"):
        try:
            value = float(fields.get(key, 0.0))
        except (TypeError, ValueError, OverflowError):
            value = 0.0
        out.append(value if math.isfinite(value) else 0.0)
    return out[0], out[1], out[2]


@dataclass
class ConnectSummary:
    """What a `sim connect` run did, and the round-trip times the client saw [ms]."""

    track: str
    condition: str
    direction: str
    frames: int
    laps: int
    obes: int
    crashes: int
    alarm_frames: int
    manual_replies: int
    sim_seconds: float
    wall_seconds: float
    rtt_ms: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def rtt_summary(seconds: list[float]) -> dict[str, float]:
    """Mean, median, p95 and max of round trips, in milliseconds."""
    if not seconds:
        return {}
    ms = sorted(1e3 * s for s in seconds)
    n = len(ms)
    return {"mean": sum(ms) / n, "median": ms[n // 2], "p95": ms[min(n - 1, int(0.95 * n))], "max": ms[-1]}


def drive_simulator(url: str, track: str, condition: str = "nominal", laps: int = 1, *, direction: str = "normal",
                    seed: int = 0, fps: float = 12.0, max_seconds: float | None = None,
                    reply_timeout: float = 10.0, connect_timeout: float = 30.0) -> ConnectSummary:
    """Drive the embedded simulator through the drive server at `url` for `laps` laps (or `max_seconds`).

    Raises BridgeError when the server cannot be reached or a reply does not come within `reply_timeout` s.
    """
    if laps < 1:
        raise ValueError(f"laps must be >= 1, got {laps}")
    from selforacle.sim.simulator import Simulator
    from selforacle.sim.tracks import lap_seconds

    start = time.perf_counter()
    sim = Simulator(track, condition, direction, seed=seed, fps=fps, cameras=("center",))
    limit_s = max_seconds if max_seconds is not None else 3 * laps * lap_seconds(sim.track)
    alarms = manual = 0
    try:
        frames, tel = sim.observe(), sim.telemetry
        with UdacityClient(url) as client:
            client.connect(connect_timeout)
            for _ in range(max(1, math.ceil(limit_s * sim.fps - 1e-9))):
                event, data = client.request(sim_telemetry(frames["center"], tel), reply_timeout)
                if event == "manual":
                    manual += 1
                alarms += int(isinstance(data, dict) and str(data.get("confidence", "1")).strip() == "-1")
                steering, throttle, brake = parse_steer(data) if event == "steer" else (0.0, 0.0, 0.0)
                frames, tel = sim.step(steering, throttle, brake)
                if sim.progress / sim.track.length >= laps:
                    break
            rtt = rtt_summary(client.rtt_seconds)
    finally:
        sim.close()
    return ConnectSummary(sim.track_name, condition, direction, sim.frame, sim.laps_completed, sim.obes,
                          sim.crashes, alarms, manual, sim.time_s, time.perf_counter() - start, rtt)
