"""Executors: local processes and Ray run the same jobs with the same results (Ray through a stand-in module)."""

import operator
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fake_ray import FakeRay
from selforacle.errors import SelfOracleError
from selforacle.study.executors import LocalExecutor, RayExecutor, make_executor

JOBS = [(2, 3), (4, 5), (6, 7)]


@pytest.mark.parametrize("workers", [1, 2])
def test_local_executor_runs_every_job(workers):
    assert sorted(LocalExecutor(workers).run(operator.mul, JOBS, "jobs")) == [6, 20, 42]


def test_ray_executor_gives_the_local_results_and_connects_to_the_address():
    ray = FakeRay()
    results = RayExecutor("ray://head:10001", ray_module=ray).run(operator.mul, JOBS, "jobs")
    assert sorted(results) == sorted(LocalExecutor(1).run(operator.mul, JOBS, "jobs"))
    assert ray.address == "ray://head:10001" and ray.remote_options == {"num_cpus": 1}


def test_ray_executor_raises_a_failed_job():
    with pytest.raises(ZeroDivisionError):
        RayExecutor(None, ray_module=FakeRay()).run(operator.truediv, [(1, 1), (1, 0)], "jobs")


def test_make_executor_checks_its_arguments():
    assert isinstance(make_executor("local", workers=3), LocalExecutor)
    assert isinstance(make_executor("ray", address="auto"), RayExecutor)
    with pytest.raises(SelfOracleError, match="unknown executor"):
        make_executor("dask")
    with pytest.raises(SelfOracleError, match="--executor ray"):
        make_executor("local", address="auto")


def test_ray_executor_without_ray_says_how_to_install_it(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(SelfOracleError, match=r"selforacle\[ray\]"):
        RayExecutor("auto").run(operator.mul, JOBS, "jobs")


WORKER_SCRIPT = """
import os, sys, time
from pathlib import Path

from selforacle.study.executors import LocalExecutor


def job(folder, i):
    Path(folder, f"{i}.pid").write_text(str(os.getpid()))
    time.sleep(120)
    return i


if __name__ == "__main__":
    LocalExecutor(2).run(job, [(sys.argv[1], 0), (sys.argv[1], 1)], "jobs")
"""


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    return "\nState:\tZ" not in state  # a zombie has died (an orphan's reaper may be slow)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the workers' parent-death signal is Linux's")
def test_workers_die_with_a_killed_study(tmp_path):
    script = tmp_path / "study.py"
    script.write_text(WORKER_SCRIPT)
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path)])
    try:
        deadline = time.time() + 60
        while len(list(tmp_path.glob("*.pid"))) < 2 and time.time() < deadline:
            time.sleep(0.2)
        pids = [int(p.read_text()) for p in tmp_path.glob("*.pid")]
        assert len(pids) == 2 and all(alive(p) for p in pids)
    finally:
        parent.kill()
        parent.wait()
    deadline = time.time() + 10
    while any(alive(p) for p in pids) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(alive(p) for p in pids)
