"""The one parallel map of the experiments: local processes or Ray tasks.

``sweep`` and ``evaluate`` run independent, deterministic jobs through
:func:`parallel_map`; the results come back as the jobs finish (each carries what it
needs to be sorted). Local workers are fresh interpreters (``spawn``: no inherited
MuJoCo, numba or torch state) with one torch thread each, since the workers already
fill the cores.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, TypeVar

from stepstone_gym.validation import check_choice, check_int

T = TypeVar("T")
BACKENDS = ("local", "ray")


def _init_worker() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"


def parallel_map(fn: Callable[[T], Any], jobs: Sequence[T], workers: int = 1,
                 backend: str = "local", address: str | None = None) -> Iterator[Any]:
    """``fn(job)`` for every job, in completion order.

    Args:
        fn: a picklable function of one job.
        jobs: the jobs (picklable).
        workers: parallel workers; 1 runs in this process (local backend).
        backend: "local" (a process pool) or "ray" (``ray.init(address)``; a local Ray
            instance with ``workers`` CPUs when ``address`` is None).
        address: the Ray cluster's address.
    """
    check_choice("backend", backend, BACKENDS)
    workers = check_int("workers", workers, minimum=1)
    if backend == "ray":
        yield from _ray_map(fn, jobs, workers, address)
    elif workers == 1:
        yield from map(fn, jobs)
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_init_worker) as pool:
            for future in as_completed([pool.submit(fn, job) for job in jobs]):
                yield future.result()


def _ray_map(fn: Callable[[T], Any], jobs: Sequence[T], workers: int,
             address: str | None) -> Iterator[Any]:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers,
                 include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(done)
    finally:
        if started:
            ray.shutdown()
