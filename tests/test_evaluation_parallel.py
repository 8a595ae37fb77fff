"""The evaluation's pieces spread over worker processes give the same stored results and files as one process."""

from __future__ import annotations

import numpy as np
import pandas as pd

from selforacle.evaluation.parallel import job_mapper, serial
from selforacle.evaluation.store import ResultsStore
from selforacle.evaluation.study_results import Labelling, MonitorInfo, compute_results

N = 500


def _study(out, workers: int) -> dict:
    rng = np.random.default_rng(3)
    infos = {"sae": MonitorInfo("sae", "SAE", 4, {0.05: 0.3, 0.01: 0.4}), "lstm": MonitorInfo("lstm", "LSTM", 1,
                                                                                              {0.05: 0.32, 0.01: 0.45})}
    grid = []
    with ResultsStore(out / "results.sqlite") as store:
        for model in ("dave2", "epoch"):
            for track in ("lake", "jungle"):
                for condition in ("nominal", "fog", "speed"):
                    m = np.zeros(N, dtype=int)
                    if condition != "nominal":
                        for start in rng.choice(np.arange(150, N - 40), 3, replace=False):
                            m[start:start + 8] = 1
                    sid = store.put_setting(model, track, condition, "normal", fps=12.0, frames=N)
                    store.put_frames(sid, np.arange(N), m, crashed=m, obe=np.zeros(N, int),
                                     intensity=np.linspace(0, 1, N))
                    ahead = np.array([m[t:t + 40].sum() for t in range(N)])  # the loss rises before each episode
                    for info in infos.values():
                        loss = rng.gamma(4.0, 0.05, N) + ahead * 0.01
                        store.put_distances(sid, info.name, np.arange(N), loss)
                    grid.append({"model": model, "track": track, "condition": condition, "direction": "normal",
                                 "laps": 1, "frames": N, "seconds": N / 12, "obes": 0, "crashes": 0,
                                 "misbehaviours": 0, "recording": f"recordings/{model}-{track}-{condition}"})
        return compute_results(store, out, infos, Labelling(), models=["dave2", "epoch"], seed=0,
                               grid=pd.DataFrame(grid), workers=workers)


def _files(out) -> dict[str, bytes]:
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in sorted(out.glob("**/*.csv"))}


def test_two_workers_store_what_one_stores(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    assert _study(one, 1) == _study(two, 2)
    assert _files(one) == _files(two) and len(_files(one)) > 5


def test_a_mapper_keeps_the_jobs_order():
    jobs = [(i, 10 - i) for i in range(7)]
    with job_mapper(2) as mapped:
        assert mapped(divmod, jobs) == serial(divmod, jobs) == [divmod(a, b) for a, b in jobs]
        assert mapped(divmod, []) == []
