"""Run `selforacle drive` in a child process (for tests, benchmarks and scripts): eventlet stays in that process.

The child binds port 0 by default and prints ``listening on http://HOST:PORT``; `ServerProcess` waits for that
line (bounded), exposes the URL, and on exit stops the child (SIGTERM, then SIGKILL) and keeps its output.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

from selforacle.bridge.client import BridgeError

_READY = re.compile(r"listening on (http://[\w.\-]+:\d+)")


class ServerProcess:
    """``with ServerProcess(["--agent", "m.pt", ...]) as server: server.url`` (host 127.0.0.1, a free port).

    `command` replaces ``python -m selforacle.bridge`` (any program that prints the same "listening on" line).
    """

    def __init__(self, args: Sequence[str], *, start_timeout: float = 120.0, env: dict[str, str] | None = None,
                 command: Sequence[str] | None = None) -> None:
        self.command = list(command) if command is not None else [sys.executable, "-m", "selforacle.bridge"]
        self.args = list(args)
        if "--port" not in self.args:
            self.args += ["--port", "0"]
        self.start_timeout = start_timeout
        self.env = {**os.environ, **(env or {})}
        self.url = ""
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self._proc: subprocess.Popen[str] | None = None
        self._ready = threading.Event()

    def _pump(self, stream: object, sink: list[str], watch: bool) -> None:
        for line in stream:  # type: ignore[attr-defined]
            sink.append(line)
            if watch and not self._ready.is_set():
                match = _READY.search(line)
                if match:
                    self.url = match.group(1)
                    self._ready.set()

    def start(self) -> ServerProcess:
        """Start the child and wait until it listens; BridgeError (with its stderr) if it does not in time."""
        self._proc = subprocess.Popen([*self.command, *self.args], stdout=subprocess.PIPE,
                                      stderr=subprocess.PIPE, text=True, env=self.env)
        for stream, sink, watch in ((self._proc.stdout, self.stdout, True), (self._proc.stderr, self.stderr, False)):
            threading.Thread(target=self._pump, args=(stream, sink, watch), daemon=True).start()
        deadline = time.monotonic() + self.start_timeout
        while not self._ready.wait(0.1):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                raise BridgeError(f"drive server did not start (exit {self._proc.returncode}): "
                                  f"{''.join(self.stderr)[-2000:]}")
        return self

    def stop(self, timeout: float = 20.0) -> int | None:
        """SIGTERM the child (it closes its recording), SIGKILL after `timeout` s; returns the exit status."""
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout)
        time.sleep(0.05)  # let the pump threads read the last lines
        return proc.returncode

    @property
    def returncode(self) -> int | None:
        return None if self._proc is None else self._proc.poll()

    def __enter__(self) -> ServerProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
