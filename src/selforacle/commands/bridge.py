"""`selforacle drive`: serve the Udacity simulator over socket.io (argument parsing only; see selforacle.bridge)."""

from __future__ import annotations

import logging
import signal
import sys
from typing import Any

import click

from selforacle.commands import HEALING_CHOICES, exits_cleanly, handover_options
from selforacle.outputs import check_outputs


def _stop_on_sigterm() -> None:
    """SIGTERM stops the server like Ctrl-C, whichever green thread the signal interrupts.

    Raised in a connection's green thread, a KeyboardInterrupt would end only that thread and the server would
    go on serving; so outside the main green thread it is thrown into the main one, through the hub. (The hub
    wakes at least twice a second, see `serve`, so the handler runs even when another OS thread took the signal.)
    """
    import greenlet

    main = greenlet.getcurrent()

    def handler(signum: int, frame: Any) -> None:
        if greenlet.getcurrent() is main:
            raise KeyboardInterrupt
        from eventlet import hubs

        hubs.get_hub().schedule_call_global(0, main.throw, KeyboardInterrupt)

    signal.signal(signal.SIGTERM, handler)


@click.command()
@click.option("--agent", required=True, help="dave2, epoch, chauffeur (default weights), a model file from sdc train, a TorchScript or ONNX file, a plugin agent or module:factory")
@click.option("--monitor", "monitor_file", type=click.Path(dir_okay=False), default=None,
              help="fitted monitor file: the online oracle whose confidence and loss are sent back")
@click.option("--epsilon", type=click.FloatRange(0.0, 1.0, min_open=True, max_open=True), default=0.05,
              show_default=True, help="false-alarm rate of the oracle's threshold")
@click.option("--host", default="127.0.0.1", show_default=True, help="address to bind (0.0.0.0: every interface)")
@click.option("--port", type=click.IntRange(0, 65535), default=4567, show_default=True, help="0: any free port")
@click.option("--record", "record", type=click.Path(file_okay=False), default=None,
              help="recording folder to write (frames + driving_log.csv)")
@click.option("--speed-limit", type=click.FloatRange(min=1.0, max=30.0), default=30.0, show_default=True,
              help="mph, for the throttle rule")
@click.option("--healing", type=click.Choice(HEALING_CHOICES), default="none", show_default=True,
              help="self-healing action while the oracle's alarm episode lasts")
@handover_options(None, "handover: the agent that drives once the takeover time has passed (any --agent spec); "
                  "without it the person at the simulator takes the wheel (confidence -1)")
@click.option("--max-laps", type=click.IntRange(min=1), default=None, help="sent to the modified simulator")
@click.option("--threads", type=click.IntRange(min=1), default=1, show_default=True, help="PyTorch CPU threads")
@click.option("--quiet", is_flag=True, help="log only warnings (as the global `selforacle -q`)")
@exits_cleanly
def drive(agent: str, monitor_file: str | None, epsilon: float, host: str, port: int, record: str | None,
          speed_limit: float, healing: str, fallback: str | None, takeover_s: float, max_laps: int | None,
          threads: int, quiet: bool) -> None:
    """Drive the Udacity simulator (or `selforacle sim connect`) with AGENT, monitored online."""
    if healing != "none" and monitor_file is None:
        raise click.UsageError("--healing needs --monitor")
    if fallback is not None and healing != "handover":
        raise click.UsageError("--fallback needs --healing handover")
    check_outputs({}, inputs={"--monitor": monitor_file, "--agent": agent,
                              **({"--fallback": fallback} if fallback else {})}, folders={"--record": record})
    from selforacle.logs import LOGGER_NAME, QUIET, configure

    configure(QUIET if quiet else logging.getLogger(LOGGER_NAME).level, timestamps=True)  # a server's log
    for noisy in ("socketio", "engineio"):  # they log every packet at INFO
        logging.getLogger(noisy).setLevel(logging.WARNING)
    from selforacle.bridge.server import build_bridge, serve

    bridge = build_bridge(agent, monitor_file, epsilon=epsilon, record=record, speed_limit=speed_limit,
                          healing=healing, max_laps=max_laps, threads=threads, fallback=fallback,
                          takeover_s=takeover_s)

    listening = []

    def ready(bound_host: str, bound_port: int) -> None:
        listening.append(bound_port)
        click.echo(f"listening on http://{bound_host}:{bound_port}", nl=True)
        sys.stdout.flush()

    _stop_on_sigterm()
    try:
        serve(bridge, host, port, on_ready=ready)
    except KeyboardInterrupt:
        pass
    finally:
        if bridge.recorder is not None:
            bridge.flush_record()
            bridge.recorder.close()
        s = bridge.stats.summary()
        if listening:
            click.echo(f"served {s['frames']} frames ({s['malformed']} malformed, {s['manual']} manual, "
                       f"{s['errors']} errors, {s['alarms']} alarm frames)"
                       + (f"; server time {s['server_ms_mean']:.2f} ms/frame" if "server_ms_mean" in s else "")
                       + (f"; recording in {record}" if record else ""))
