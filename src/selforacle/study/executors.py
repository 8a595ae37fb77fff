"""Where the study's independent jobs (data collection, simulations) run: local worker processes or a Ray cluster.

Both executors take the same module-level job functions and argument tuples, so a study gives the same results
on either; only the place the work happens changes. Ray is optional (`pip install selforacle[ray]`): every node
needs selforacle installed and must see the study folder at the same path (a shared file system), because each
job writes its recording there and the study reads them back.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from typing import Any, Protocol

from tqdm.auto import tqdm

from selforacle.errors import SelfOracleError
from selforacle.logs import show_progress

EXECUTORS = ("local", "ray")


def _die_with_parent(parent: int) -> None:
    """Worker initializer: the worker is killed when the study process dies (Linux: PR_SET_PDEATHSIG), so a killed
    study leaves no worker finishing a job into the folder that the next invocation writes too."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):  # no libc prctl: the parent check below remains
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # 1 = PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the study died before the worker could ask to die with it
        os._exit(1)


class Executor(Protocol):
    """Runs func(*job) for every job, with a progress bar; raises the first job failure."""

    def run(self, func: Callable[..., Any], jobs: Sequence[tuple], desc: str) -> list[Any]: ...


class LocalExecutor:
    """Jobs in `workers` spawned processes on this machine (in this process when workers is 1)."""

    def __init__(self, workers: int = 2) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.workers = int(workers)

    def run(self, func: Callable[..., Any], jobs: Sequence[tuple], desc: str) -> list[Any]:
        results: list[Any] = []
        if not jobs:
            return results
        with tqdm(total=len(jobs), desc=desc, unit="job", disable=not show_progress()) as bar:
            if self.workers == 1:
                for job in jobs:
                    results.append(func(*job))
                    bar.update(1)
                return results
            # spawn, not fork: forking after PyTorch has run OpenMP threads can hang the children
            with ProcessPoolExecutor(max_workers=self.workers, mp_context=get_context("spawn"),
                                     initializer=_die_with_parent, initargs=(os.getpid(),)) as pool:
                for future in as_completed([pool.submit(func, *job) for job in jobs]):
                    results.append(future.result())
                    bar.update(1)
        return results


class RayExecutor:
    """Jobs as Ray tasks (one CPU each) on the cluster at `address` ('auto', 'ray://host:10001', or None: local)."""

    def __init__(self, address: str | None = None, *, ray_module: Any = None) -> None:
        self.address = address
        self._ray = ray_module

    def _connect(self) -> Any:
        ray = self._ray
        if ray is None:
            try:
                import ray  # type: ignore[import-not-found, no-redef]
            except ImportError:
                raise SelfOracleError("the Ray executor needs Ray: pip install 'selforacle[ray]'") from None
            self._ray = ray
        if not ray.is_initialized():
            ray.init(address=self.address, ignore_reinit_error=True, log_to_driver=False)
        return ray

    def run(self, func: Callable[..., Any], jobs: Sequence[tuple], desc: str) -> list[Any]:
        if not jobs:
            return []
        ray = self._connect()
        task = ray.remote(num_cpus=1)(func)
        pending = [task.remote(*job) for job in jobs]
        results: list[Any] = []
        with tqdm(total=len(jobs), desc=f"{desc} (ray)", unit="job", disable=not show_progress()) as bar:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                results.extend(ray.get(done))  # re-raises a failed task's exception here
                bar.update(len(done))
        return results


def make_executor(name: str = "local", *, workers: int = 2, address: str | None = None) -> Executor:
    """'local' (worker processes) or 'ray' (a Ray cluster at `address`)."""
    if name == "local":
        if address:
            raise SelfOracleError("--address is for --executor ray")
        return LocalExecutor(workers)
    if name == "ray":
        return RayExecutor(address)
    raise SelfOracleError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
