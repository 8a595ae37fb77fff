"""Executors: local processes and Ray run the same jobs with the same results (Ray through a stand-in module)."""

import operator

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
