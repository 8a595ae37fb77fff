"""The simulator's side of the protocol: a python-socketio 4.x client, and the embedded simulator driven through it.

`UdacityClient` behaves like the Udacity simulator on the wire (send `telemetry`, wait for `steer` or `manual`)
and times each round trip. `RemoteAgent` is an `selforacle.control.Agent` whose commands come from a drive
server: each frame goes out with the modified simulator's fields, the reply is the command. `drive_simulator`
(`selforacle sim connect`) is the embedded simulator's own runner (`selforacle.sim.runner.run_simulation`) driven
by a RemoteAgent, for `laps` laps or `max_seconds` simulated seconds. The client uses real threads, not eventlet.
"""

from __future__ import annotations

import dataclasses
import math
import queue
import threading
import time
import warnings
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from selforacle.bridge.protocol import BridgeError, encode_telemetry

if TYPE_CHECKING:
    from selforacle.sim.runner import RunSummary

__all__ = ["BridgeError", "RemoteAgent", "UdacityClient", "connect_dict", "drive_simulator", "parse_steer",
           "sim_telemetry"]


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


def rtt_summary(seconds: list[float]) -> dict[str, float]:
    """Mean, median, p95 and max of round trips, in milliseconds."""
    if not seconds:
        return {}
    ms = sorted(1e3 * s for s in seconds)
    n = len(ms)
    return {"mean": sum(ms) / n, "median": ms[n // 2], "p95": ms[min(n - 1, int(0.95 * n))], "max": ms[-1]}


class RemoteAgent:
    """An `Agent` served by the drive server at `url`: each call sends the frame and telemetry as the modified
    simulator does and returns the reply's (steering, signed throttle: -brake while braking).

    A `manual` reply (the server has nothing to say) is (0, 0). `alarm_frames` counts replies with confidence
    -1 (the server's oracle alarmed or its healing acted), `manual_replies` the manual ones; the round trips are
    in `client.rtt_seconds`. Use it as a context manager (connect on enter, disconnect on exit).
    """

    def __init__(self, url: str, *, reply_timeout: float = 10.0, connect_timeout: float = 30.0,
                 transports: tuple[str, ...] = ("websocket",)) -> None:
        self.url = url
        self.reply_timeout = reply_timeout
        self.connect_timeout = connect_timeout
        self.client = UdacityClient(url, transports=transports)
        self.alarm_frames = 0
        self.manual_replies = 0

    def connect(self) -> RemoteAgent:
        """Connect (BridgeError when the server cannot be reached or sends no first `steer`)."""
        self.client.connect(self.connect_timeout)
        return self

    def __call__(self, frame: np.ndarray | None, telemetry: Mapping[str, Any]) -> tuple[float, float]:
        if frame is None:
            raise BridgeError("a drive server needs rendered frames")
        event, data = self.client.request(sim_telemetry(frame, telemetry), self.reply_timeout)
        if event != "steer":
            self.manual_replies += 1
            return 0.0, 0.0
        self.alarm_frames += int(isinstance(data, dict) and str(data.get("confidence", "1")).strip() == "-1")
        steering, throttle, brake = parse_steer(data)
        return steering, -brake if brake > 0 else throttle

    def close(self) -> None:
        self.client.close()

    def __enter__(self) -> RemoteAgent:
        return self.connect()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"RemoteAgent({self.url!r})"


def drive_simulator(url: str, track: str, condition: str = "nominal", laps: int = 1, *, direction: str = "normal",
                    seed: int = 0, fps: float = 12.0, max_seconds: float | None = None,
                    reply_timeout: float = 10.0, connect_timeout: float = 30.0) -> RunSummary:
    """Drive the embedded simulator with the commands of the drive server at `url` for `laps` laps (or
    `max_seconds`): the simulator's runner with a `RemoteAgent` (the server's command applied as it is, no
    speed limit of its own). `alarms` counts the frames the server answered with confidence -1; `extra` adds
    url, manual_replies and rtt_ms (mean, median, p95, max).

    Raises BridgeError when the server cannot be reached or a reply does not come within `reply_timeout` s.
    """
    if laps < 1:
        raise ValueError(f"laps must be >= 1, got {laps}")
    from selforacle.sim.runner import run_simulation

    start = time.perf_counter()
    with RemoteAgent(url, reply_timeout=reply_timeout, connect_timeout=connect_timeout) as agent:
        summary = run_simulation(track, condition, laps, agent, None, direction=direction, speed_limit=None,
                                 max_seconds=max_seconds, seed=seed, fps=fps, progress=False)
        rtt = rtt_summary(agent.client.rtt_seconds)
    extra = {**summary.extra, "url": url, "manual_replies": agent.manual_replies, "rtt_ms": rtt}
    return dataclasses.replace(summary, alarms=agent.alarm_frames, wall_seconds=time.perf_counter() - start,
                               extra=extra)


def connect_dict(summary: RunSummary) -> dict[str, Any]:
    """`summary.to_dict()` plus the keys `sim connect --json` printed before it was the simulator's runner:
    alarm_frames (= alarms), manual_replies and rtt_ms."""
    return {**summary.to_dict(), "alarm_frames": summary.alarms,
            "manual_replies": summary.extra.get("manual_replies", 0), "rtt_ms": summary.extra.get("rtt_ms", {})}
