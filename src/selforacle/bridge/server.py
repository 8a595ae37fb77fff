"""The drive server: what the Udacity simulator connects to (socket.io over Engine.IO 3, port 4567).

`Bridge` is an adapter without I/O: it decodes one `telemetry` packet, runs the control step that the embedded
simulator's runner runs too (`selforacle.control.Controller`: online oracle, driving model, self-healing),
encodes the reply and records the frame. `make_app` wraps it in a python-socketio 4.x server and `serve` runs
that on eventlet's WSGI server. Eventlet is used *without* `eventlet.monkey_patch()`: only the listening socket
and the WSGI server are eventlet's, so nothing else in the process (PyTorch, files, threads) is patched. The
model runs inside the request's green thread; one simulator is served at a time, so nothing waits on it.
"""

from __future__ import annotations

import logging
import math
import os
import socket
import statistics
import time
import warnings
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from selforacle.bridge.protocol import (
    FRAME_SHAPE,
    SAFE_COMMAND,
    BridgeError,
    Command,
    PacketError,
    Telemetry,
    decode_telemetry,
    encode_steer,
    is_manual,
    wire_throttle,
)
from selforacle.control import Agent, Controller, Oracle, reset
from selforacle.errors import DataError
from selforacle.healing import (  # noqa: F401  (SLOW_MPH, HealingPolicy: old imports)
    SLOW_MPH,
    TAKEOVER_S,
    HealingPolicy,
    check_action,
    takeover_frames,
)

if TYPE_CHECKING:
    from selforacle.bridge.recorder import BridgeRecorder
    from selforacle.monitors.base import Monitor

log = logging.getLogger("selforacle.bridge")

#: A recurring problem (malformed packets, frames that fail) is logged at most once per this many seconds, with
#: a count of those in between, so a flood cannot fill a disk.
LOG_INTERVAL_S = 1.0

#: Frames per second the takeover delay is counted in: the rate of the recordings the driving models learnt from.
BRIDGE_FPS = 12.0

#: Largest socket.io message accepted over HTTP polling [bytes] (a telemetry packet is ~20-40 kB).
MAX_MESSAGE_BYTES = 4_000_000


@dataclass
class BridgeStats:
    """Counters of a server's life and its own time per served frame [s] (the most recent 100,000).

    `server_seconds` is wall time (decode + model + monitor + encoding), `cpu_seconds` the handler thread's CPU
    time for the same work (what it costs without other processes competing for the cores).
    """

    frames: int = 0
    malformed: int = 0
    manual: int = 0
    errors: int = 0
    connects: int = 0
    alarms: int = 0
    server_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))
    record_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))
    cpu_seconds: deque[float] = field(default_factory=lambda: deque(maxlen=100_000))

    def summary(self) -> dict[str, Any]:
        """Counts and server time per frame (mean, median, p95) in milliseconds."""
        times = sorted(self.server_seconds)
        out: dict[str, Any] = {"frames": self.frames, "malformed": self.malformed, "manual": self.manual,
                               "errors": self.errors, "connects": self.connects, "alarms": self.alarms}
        if times:
            out.update(server_ms_mean=1e3 * statistics.fmean(times), server_ms_median=1e3 * times[len(times) // 2],
                       server_ms_p95=1e3 * times[min(len(times) - 1, int(0.95 * len(times)))])
        if self.cpu_seconds:
            out["server_cpu_ms_mean"] = 1e3 * statistics.fmean(self.cpu_seconds)
        if self.record_seconds:
            out["record_ms_mean"] = 1e3 * statistics.fmean(self.record_seconds)
        return out


class ThrottledLog:
    """Log a recurring problem at most once per `interval` seconds, saying how many occurred since the last line.

    A traceback (`exc_info`) is logged with the first line only: the later ones repeat it.
    """

    def __init__(self, interval: float = LOG_INTERVAL_S, clock: Callable[[], float] = time.monotonic) -> None:
        self.interval = interval
        self.clock = clock
        self.last = -math.inf
        self.unlogged = 0
        self.lines = 0

    def __call__(self, level: int, message: str, *args: Any, exc_info: bool = False) -> bool:
        """Log `message % args` unless a line was logged less than `interval` ago; True when logged."""
        now = self.clock()
        if now - self.last < self.interval:
            self.unlogged += 1
            return False
        if self.unlogged:
            message, args = message + " (%d more since the last report)", (*args, self.unlogged)
        self.last, self.unlogged = now, 0
        log.log(level, message, *args, exc_info=exc_info and self.lines == 0)
        self.lines += 1
        return True


class Bridge:
    """Serve one simulator: telemetry in, steering/throttle/brake/confidence/loss out.

    Parameters
    ----------
    agent : an `selforacle.control.Agent`: ``agent(frame (160, 320, 3) uint8 RGB, telemetry {'speed': mph,
        ...}) -> (steering, throttle)``, optionally with ``reset()`` (see `selforacle.sdc.agent.load_agent`).
    oracle : an `selforacle.control.Oracle` (`selforacle.oracle.OnlineOracle`), or None to drive without a
        monitor (confidence always 1).
    healing : the healing policy's action (`selforacle.healing`): 'none', 'slow' (speed limit `SLOW_MPH`), 'stop'
        (full brake) or 'handover', for as long as the oracle's alarm episode lasts; `confidence` is -1 on every
        frame it acts on (with 'handover': the person at the modified simulator takes the wheel).
    fallback : with 'handover', the `Agent` whose command is sent once `takeover_frames` of the episode have
        passed (None: the driving model's command under 'slow' stays, for the person at the simulator).
    takeover_frames : frames of an episode before the fallback drives.
    recorder : a `selforacle.bridge.recorder.BridgeRecorder`, or None.
    max_laps : sent with every steer for the modified simulator (None: not sent).
    defer_record : keep each frame's recording row until `flush_record()` (the server writes it after the
        reply has gone out, so disk time is not in the round trip); False writes it inside `on_telemetry`.
    """

    def __init__(self, agent: Agent, oracle: Oracle | None = None, *, healing: str = "none",
                 recorder: BridgeRecorder | None = None, max_laps: int | None = None,
                 shape: tuple[int, int, int] = FRAME_SHAPE, defer_record: bool = False,
                 fallback: Agent | None = None, takeover_frames: int = 0) -> None:
        self.controller = Controller(agent, oracle, healing=healing, fallback=fallback,
                                     takeover_frames=takeover_frames)
        self.agent = agent
        self.oracle = oracle
        self.healing = healing
        self.policy = self.controller.policy
        self.recorder = recorder
        self.max_laps = max_laps
        self.shape = shape
        self.stats = BridgeStats()
        self.defer_record = defer_record
        self._pending: tuple[Any, ...] | None = None
        self._log_malformed = ThrottledLog()
        self._log_error = ThrottledLog()

    def reset(self) -> None:
        """Start a new stream: forget the agent's history, the oracle's window and its alarm episode."""
        self.controller.reset()
        reset(getattr(self.recorder, "tracker", None))

    def on_connect(self) -> dict[str, str]:
        """A simulator connected: reset, and return the first `steer` (all zeros)."""
        self.stats.connects += 1
        self.reset()
        return encode_steer(SAFE_COMMAND, self.max_laps)

    def on_telemetry(self, data: Any) -> tuple[str, dict[str, str]]:
        """(event, payload) answering one `telemetry` packet: ('manual', {}) without data, else ('steer', ...)."""
        if is_manual(data):
            self.stats.manual += 1
            return "manual", {}
        start, cpu_start = time.perf_counter(), time.thread_time()
        try:
            telemetry = decode_telemetry(data, self.shape)
        except PacketError as exc:
            self._malformed(str(exc))
            return "steer", encode_steer(SAFE_COMMAND, self.max_laps)
        except Exception as exc:  # a decoder failure nobody foresaw is still a malformed packet
            self._malformed(f"{type(exc).__name__}: {exc}")
            return "steer", encode_steer(SAFE_COMMAND, self.max_laps)
        try:
            command = self._drive(telemetry)
        except Exception as exc:  # a model or disk error must not stop the server
            self.stats.errors += 1
            self._log_error(logging.ERROR, "cannot serve frame %d (error #%d): %s", self.stats.frames,
                            self.stats.errors, exc, exc_info=True)
            command = SAFE_COMMAND
        self.stats.frames += 1
        payload = encode_steer(command, self.max_laps)
        self.stats.server_seconds.append(time.perf_counter() - start)
        self.stats.cpu_seconds.append(time.thread_time() - cpu_start)
        return "steer", payload

    def _malformed(self, reason: str) -> None:
        self.stats.malformed += 1
        self._log_malformed(logging.WARNING, "malformed telemetry #%d answered with steering 0, throttle 0: %s",
                            self.stats.malformed, reason)

    def _drive(self, telemetry: Telemetry) -> Command:
        info = {"speed": telemetry.speed, "steering": telemetry.steering, "throttle": telemetry.throttle,
                **telemetry.extra}
        control = self.controller.step(telemetry.image, info)
        self.stats.alarms += int(control.alarm)
        throttle = wire_throttle(control.throttle, control.brake)
        if self.recorder is not None:
            self.flush_record()  # a row still pending from the previous frame goes first
            self._pending = (telemetry, control.steering, throttle, control.brake, control.confidence, control.step)
            if not self.defer_record:
                self.flush_record()
        return Command(control.steering, throttle, control.brake, control.confidence, control.loss)

    @property
    def has_pending_record(self) -> bool:
        """True while the last served frame's recording row waits for `flush_record()`."""
        return self._pending is not None

    def flush_record(self) -> None:
        """Write the recording row of the last served frame, if one is pending (errors are logged, not raised)."""
        pending, self._pending = self._pending, None
        if pending is None or self.recorder is None:
            return
        start = time.perf_counter()
        try:
            self.recorder.write(*pending)
        except Exception as exc:  # a full disk must not stop the car
            self.stats.errors += 1
            log.exception("cannot record frame: %s", exc)
        self.stats.record_seconds.append(time.perf_counter() - start)


def make_app(bridge: Bridge) -> Any:
    """A python-socketio 4.x server (eventlet mode) speaking the simulator's protocol, as a WSGI app.

    Recording rows are written after each reply is sent (`Bridge.defer_record`).

    Besides the simulator's events it answers `stats` with `Bridge.stats.summary()` (for benchmarks).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # eventlet's deprecation notice, printed when socketio imports it
        import socketio

    sio = socketio.Server(async_mode="eventlet", logger=False, engineio_logger=False, always_connect=True,
                          max_http_buffer_size=MAX_MESSAGE_BYTES)

    @sio.on("connect")
    def connect(sid: str, environ: dict[str, Any]) -> None:
        log.info("simulator connected (%s)", sid)
        sio.emit("steer", data=bridge.on_connect(), room=sid)

    bridge.defer_record = True

    @sio.on("telemetry")
    def telemetry(sid: str, *args: Any) -> None:
        data = args[0] if len(args) == 1 else (None if not args else ("unexpected arguments", len(args)))
        event, payload = bridge.on_telemetry(data)
        sio.emit(event, data=payload, room=sid)
        if bridge.has_pending_record:
            sio.sleep(0)  # let the writer green thread send the reply before the disk work
            bridge.flush_record()

    @sio.on("stats")
    def stats(sid: str, *args: Any) -> None:
        sio.emit("stats", data=bridge.stats.summary(), room=sid)

    @sio.on("disconnect")
    def disconnect(sid: str) -> None:
        log.info("simulator disconnected (%s)", sid)

    return socketio.WSGIApp(sio)


def serve(bridge: Bridge, host: str = "127.0.0.1", port: int = 4567, *,
          on_ready: Callable[[str, int], None] | None = None) -> None:
    """Listen on host:port (port 0: any free port) and serve until interrupted; `on_ready(host, port)` first."""
    import eventlet
    import eventlet.wsgi

    app = make_app(bridge)
    if host not in ("127.0.0.1", "localhost", "::1"):
        log.warning("binding %s: the drive server is reachable from other machines", host)
    try:
        listener = eventlet.listen((host, port), family=socket.AF_INET6 if ":" in host else socket.AF_INET)
    except OSError as exc:
        raise BridgeError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    bound_host, bound_port = listener.getsockname()[:2]

    def heartbeat() -> None:
        # Python runs signal handlers only when the main thread wakes; an idle hub would sleep in epoll for
        # ever when another OS thread (PyTorch's) received SIGTERM. Waking it twice a second bounds that.
        while True:
            eventlet.sleep(0.5)

    eventlet.spawn_n(heartbeat)
    if on_ready is not None:
        on_ready(bound_host, bound_port)
    try:
        eventlet.wsgi.server(listener, app, log_output=False, debug=False)
    finally:
        listener.close()


def build_bridge(agent: str | Agent, monitor: str | os.PathLike | Monitor | None = None, *, epsilon: float = 0.05, record: str | None = None,
                 speed_limit: float = 30.0, healing: str = "none", max_laps: int | None = None,
                 threads: int | None = None, fallback: str | Agent | None = None, takeover_s: float = TAKEOVER_S,
                 fps: float = BRIDGE_FPS) -> Bridge:
    """A Bridge from specs: `agent` a model name/file (see `load_agent`) or a callable, `monitor` a monitor
    file or a fitted monitor, `record` a folder for the recording (None: none); with healing 'handover',
    `fallback` (a spec like `agent`, or a callable) drives from `takeover_s` after an episode's start, counted in
    frames at `fps` (the simulator's telemetry rate)."""
    check_action(healing)
    if fallback is not None and healing != "handover":
        raise DataError("a fallback driver drives only with healing 'handover'")
    if threads is not None:
        import torch

        torch.set_num_threads(threads)
    if not callable(agent):
        from selforacle.sdc.agent import load_agent

        agent = load_agent(agent, speed_limit=speed_limit)
    if fallback is not None and not callable(fallback):
        from selforacle.sdc.agent import load_agent

        fallback = load_agent(fallback, speed_limit=speed_limit)
    oracle = None
    if monitor is not None:
        from selforacle.monitors import load_monitor
        from selforacle.oracle import OnlineOracle

        oracle = OnlineOracle(load_monitor(monitor) if isinstance(monitor, str | os.PathLike) else monitor, epsilon=epsilon)
    recorder = None
    if record is not None:
        from selforacle.bridge.recorder import BridgeRecorder
        from selforacle.data.recordings import LOG_NAME

        log_path = Path(record) / LOG_NAME
        if log_path.is_file():
            with open(log_path, encoding="utf-8", errors="replace") as fh:
                rows = sum(1 for _, line in zip(range(2), fh, strict=False) if line.strip())
            if rows > 1:  # a header alone (a server that never served) may be overwritten
                raise DataError(f"{log_path} already holds a recording: record into a new folder")

        recorder = BridgeRecorder(record, monitor=oracle is not None)
    return Bridge(agent, oracle, healing=healing, recorder=recorder, max_laps=max_laps, fallback=fallback,
                  takeover_frames=takeover_frames(takeover_s, fps))
