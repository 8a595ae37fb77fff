"""The evaluation's independent pieces, spread over worker processes: each scope and monitor's Table 1 cells with
their bootstrap intervals, each monitor's RQ2 rows and filter-k sweep. Every piece is a pure, seeded function of
its inputs, so the values are the same in one process or several; a study machine's cores share the work.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context
from typing import Any

import pandas as pd

from selforacle.evaluation.metrics import evaluate_grid, grid_windows
from selforacle.evaluation.protocol_tables import protocol_cells, rq2_rows

#: `mapper(func, jobs)`: func(*job) for each job, in order.
Mapper = Callable[[Callable[..., Any], Sequence[tuple]], list]


def serial(func: Callable[..., Any], jobs: Sequence[tuple]) -> list:
    """The jobs one after the other in this process."""
    return [func(*job) for job in jobs]


@contextmanager
def job_mapper(workers: int) -> Iterator[Mapper]:
    """A `Mapper` on `workers` spawned processes (started when first needed), or `serial` for one worker."""
    if workers <= 1:
        yield serial
        return
    pool: list[ProcessPoolExecutor] = []

    def mapped(func: Callable[..., Any], jobs: Sequence[tuple]) -> list:
        if len(jobs) < 2:
            return serial(func, jobs)
        if not pool:
            pool.append(ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")))
        return list(pool[0].map(func, *zip(*jobs, strict=True)))

    try:
        yield mapped
    finally:
        for p in pool:
            p.shutdown(cancel_futures=True)


def cells_job(unexpected: pd.DataFrame | None, nominal: pd.DataFrame | None, thetas: Mapping[float, float],
              seed: int, tracks: Mapping[str, str]) -> dict[str, Any]:
    """`protocol_cells` of one scope and monitor."""
    return protocol_cells(unexpected, nominal, thetas, seed=seed, tracks=tracks)


def rq2_job(name: str, unexpected: pd.DataFrame, nominal: pd.DataFrame, grid: dict[str, Any], theta: float,
            fps: float) -> list[dict[str, Any]]:
    """One monitor's RQ2 rows: its windows at each reaction period (`grid_windows` with `grid`), every protocol."""
    windows = [(r, w) for _, r, w in grid_windows(unexpected, **grid)]
    nominal_windows = {r: w for _, r, w in grid_windows(nominal, **grid)} if len(nominal) else {}
    return rq2_rows(name, windows, nominal_windows, theta, fps)


def k_sweep_job(unexpected: pd.DataFrame, theta: float, reaction: int, filter_ks: Sequence[int], window: int,
                healing: int) -> pd.DataFrame:
    """One monitor's metrics at `theta` for each filter length."""
    return evaluate_grid(unexpected, [theta], reactions=[reaction], filter_ks=filter_ks, window=window,
                         healing=healing)
