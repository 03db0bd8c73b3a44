"""Fork safety: a process forked after its parent used the solver estimates in the child.

rayon's thread pools do not survive ``fork`` (the child has the pool's bookkeeping, not its
threads); before the binding ran its solves on a pool it rebuilds in a new process, the child's
first ``estimate()`` waited forever. That is how ``multiprocessing`` starts its workers on Linux
(the ``fork`` start method), and how many users calibrate one log per process.

Each child runs under a deadline, so a regression fails here instead of hanging CI; the results
are checked against the parent's own solve of the same readings (same data, same solver: equal
to rounding).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import time

import numpy as np
import pytest
from conftest import encoder_gps_events, feed, new_encoder_gps_problem
from roamfree import sim

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="os.fork is POSIX-only")

#: a child's estimate takes well under a second here; a child that has not answered by then hangs
DEADLINE = 60.0


def _events(seed: int):
    scenario = sim.DiffDriveScenario(duration=10.0, encoder_rate=50.0, seed=seed)
    return encoder_gps_events(scenario)


def _calibrate(seed: int) -> np.ndarray:
    """r and L calibrated from one simulated log (a worker's job)."""
    problem = new_encoder_gps_problem()
    feed(problem, _events(seed))
    problem.estimate(iterations=30)
    return np.concatenate([problem.get_parameter("Odo_r"), problem.get_parameter("Odo_L")])


def _estimate_and_covariance(problem) -> np.ndarray:
    problem.estimate(iterations=30)
    covariance = problem.get_parameter_covariance("Odo_r")
    return np.concatenate([problem.get_parameter("Odo_r"), problem.get_parameter("Odo_L"), covariance.ravel()])


def _wait(pid: int, deadline: float) -> int:
    """The child's exit status; kills it and fails if it is not done by the deadline."""
    end = time.monotonic() + deadline
    while time.monotonic() < end:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return status
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    pytest.fail(f"the forked child did not finish within {deadline} s: estimate() hangs after fork")


def _in_child(work, problem) -> np.ndarray:
    """Run ``work(problem)`` in a forked child; its result comes back through a pipe."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never return into pytest
        os.close(read_end)
        code = 1
        try:
            signal.alarm(int(DEADLINE) + 5)  # a hung child dies even if the parent is gone
            payload = np.asarray(work(problem), dtype=np.float64).tobytes()
            os.write(write_end, payload)
            code = 0
        finally:
            os.close(write_end)
            os._exit(code)
    os.close(write_end)
    status = _wait(pid, DEADLINE)
    with os.fdopen(read_end, "rb") as pipe:
        payload = pipe.read()
    assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0, f"the child failed (status {status})"
    return np.frombuffer(payload, dtype=np.float64)


def test_a_problem_used_before_fork_estimates_in_the_child():
    events = _events(seed=1)
    parent = new_encoder_gps_problem()
    feed(parent, events[: len(events) // 2])
    parent.estimate(iterations=30)  # the parent's solver threads are running now
    feed(parent, events[len(events) // 2 :])
    # the child solves the inherited problem, and a new one; the parent then solves its own
    inherited = _in_child(_estimate_and_covariance, parent)
    fresh = _in_child(lambda _: _calibrate(seed=1), None)
    expected = _estimate_and_covariance(parent)
    np.testing.assert_allclose(inherited, expected, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fresh, _calibrate(seed=1), rtol=1e-9, atol=1e-12)


def test_a_multiprocessing_pool_with_the_fork_start_method_calibrates_in_parallel():
    _calibrate(seed=0)  # the parent has used the solver before the pool forks
    seeds = [2, 3, 4]
    context = multiprocessing.get_context("fork")
    pool = context.Pool(processes=2)
    try:
        results = pool.map_async(_calibrate, seeds).get(timeout=DEADLINE)
    except multiprocessing.TimeoutError:
        pool.terminate()
        pytest.fail(f"the fork-started pool did not finish within {DEADLINE} s: estimate() hangs after fork")
    else:
        pool.close()
    finally:
        pool.join()
    for seed, result in zip(seeds, results):
        np.testing.assert_allclose(result, _calibrate(seed), rtol=1e-9, atol=1e-12)


@pytest.mark.skipif(sys.platform != "linux", reason="the fork start method's default platform")
def test_the_child_of_a_child_estimates_too():
    """A pool rebuilt in a child must itself be rebuilt in the grandchild."""
    _calibrate(seed=0)

    def grandchild(_):
        return _in_child(lambda __: _calibrate(seed=5), None)

    np.testing.assert_allclose(_in_child(grandchild, None), _calibrate(seed=5), rtol=1e-9, atol=1e-12)
