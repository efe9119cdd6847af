"""Parallel inner solves: a process pool and a real Dask cluster give the serial result."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from ioc.app.specs import ProblemSpec, SpecError
from ioc.app.tasks import two_link_arm_problem
from ioc.learn import DirectLossMinimization, MaxMarginPlanning, Runner
from ioc.types import Trajectory
from tests.learn.arm import HELD_OUT, SOLVER, STARTS, W_TRUE, perturbed_weights

SPEC = ProblemSpec(
    "ioc.app.tasks:two_link_arm_problem",
    robot="planar_arm",
    robot_options={"n_links": 2},
    options={"x0": STARTS[0]},
)


@cache
def six_demos():
    problem = SPEC.build()
    clean = []
    for x0 in np.concatenate((STARTS, HELD_OUT[:2])):
        result = SOLVER.solve(problem.with_x0(x0))
        clean.append(result.trajectory)
    rng = np.random.default_rng(3)
    return tuple(
        Trajectory(
            d.xs + 0.01 * rng.standard_normal(d.xs.shape),
            d.us + 0.01 * rng.standard_normal(d.us.shape),
        )
        for d in clean
    )


def _learner():
    return DirectLossMinimization(SOLVER, max_iter=8)


@cache
def serial_fit():
    w0 = perturbed_weights(np.random.default_rng(1), spread=0.3)
    return _learner().fit(six_demos(), SPEC, weights_init=w0), w0


def test_spec_builds_once_per_thread_and_equals_the_direct_problem():
    import robots

    problem = SPEC.build()
    assert SPEC.build() is problem
    direct = two_link_arm_problem(robots.load("planar_arm", n_links=2), STARTS[0])
    np.testing.assert_array_equal(problem.x0, direct.x0)
    assert problem.cost.names == direct.cost.names
    import pickle

    assert len(pickle.dumps(SPEC)) < 600  # a task ships the spec, not the model


def test_spec_errors_name_the_problem():
    with pytest.raises(SpecError, match="module:function"):
        ProblemSpec("ioc.app.tasks.two_link_arm_problem")
    with pytest.raises(SpecError, match="JSON values"):
        ProblemSpec("ioc.app.tasks:x", options={"f": print})
    with pytest.raises(SpecError, match="cannot be imported"):
        ProblemSpec("ioc.app.tasks:no_such_builder").build()


def test_a_problem_travels_to_the_workers_as_it_is():
    """Problems are picklable: no spec needed (each worker makes its own data)."""
    fit, w0 = serial_fit()
    with ProcessPoolExecutor(2) as pool:
        parallel = _learner().fit(six_demos(), SPEC.build(), weights_init=w0, runner=Runner(pool))
    np.testing.assert_array_equal(parallel.weights, fit.weights)


def test_spec_and_problem_templates_give_the_same_fit():
    fit, w0 = serial_fit()
    direct = _learner().fit(six_demos(), SPEC.build(), weights_init=w0)
    np.testing.assert_array_equal(fit.weights, direct.weights)
    cos = fit.weights @ W_TRUE / np.linalg.norm(fit.weights) / np.linalg.norm(W_TRUE)
    assert cos > 0.99


def test_process_pool_gives_the_serial_fit():
    fit, w0 = serial_fit()
    with ProcessPoolExecutor(2) as pool:
        parallel = _learner().fit(six_demos(), SPEC, weights_init=w0, runner=Runner(pool))
    np.testing.assert_allclose(parallel.weights, fit.weights, rtol=0, atol=1e-10)
    assert parallel.inner_solves == fit.inner_solves
    assert parallel.iterations == fit.iterations


def test_max_margin_on_a_process_pool_gives_the_serial_fit():
    learner = MaxMarginPlanning(SOLVER, max_iter=4)
    demos = six_demos()[:3]
    serial = learner.fit(demos, SPEC)
    with ProcessPoolExecutor(2) as pool:
        parallel = learner.fit(demos, SPEC, runner=Runner(pool))
    np.testing.assert_allclose(parallel.weights, serial.weights, rtol=0, atol=1e-10)


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two worker processes on 127.0.0.1, shut down at the end."""
    distributed = pytest.importorskip("distributed")
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    if dask is None:
        pytest.skip("the dask command is not installed")
    file = tmp_path / "scheduler.json"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    common = ["--no-dashboard"]
    processes = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--scheduler-file",
             str(file), *common],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
        )
    ]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not file.exists():
            if time.monotonic() > deadline or processes[0].poll() is not None:
                pytest.fail("the dask scheduler did not start within 60 s")
            time.sleep(0.2)
        for _ in range(2):
            processes.append(
                subprocess.Popen(
                    [dask, "worker", "--scheduler-file", str(file), "--host", "127.0.0.1",
                     "--nthreads", "1", "--nworkers", "1", *common],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                )
            )  # fmt: skip
        client = distributed.Client(scheduler_file=str(file), timeout=60)
        client.wait_for_workers(2, timeout=90)
        yield client
        client.close()
    finally:
        for process in processes[::-1]:
            process.terminate()
        for process in processes[::-1]:
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                process.kill()


@pytest.mark.slow
def test_dask_cluster_gives_the_serial_fit(dask_cluster):
    fit, w0 = serial_fit()
    assert len(dask_cluster.scheduler_info()["workers"]) == 2
    executor = dask_cluster.get_executor()
    parallel = _learner().fit(six_demos(), SPEC, weights_init=w0, runner=Runner(executor))
    np.testing.assert_allclose(parallel.weights, fit.weights, rtol=0, atol=1e-10)
    assert parallel.inner_solves == fit.inner_solves
