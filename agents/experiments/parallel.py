"""The one parallel map of the experiments: local processes or Ray tasks.

``sweep`` and ``evaluate`` run independent, deterministic jobs through
:func:`parallel_map`; the results come back as the jobs finish (each carries what it
needs to be sorted). Local workers are fresh interpreters (``spawn``: no inherited
MuJoCo, numba or torch state) with one torch thread each, since the workers already
fill the cores. :func:`run_streamed` adds the records stream
(:mod:`agents.experiments.records`): the tasks a stream already holds are skipped, each
finished one is on disk at once, and Ctrl-C stops the workers and raises
:class:`~agents.experiments.records.Interrupted`.

Stopping: the workers ignore SIGINT (a terminal's Ctrl-C reaches the whole process
group; the driver alone decides), and when the consumer stops early (Ctrl-C, an error,
the generator closed) the pool's processes are terminated at once and the Ray tasks
cancelled, instead of waiting for the jobs still queued.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Hashable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import closing
from typing import Any, TypeVar

from tqdm import tqdm

from agents.experiments.records import Interrupted, RecordStream
from stepstone_gym.validation import check_choice, check_int

T = TypeVar("T")
BACKENDS = ("local", "ray")


def _init_worker() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # tqdm's default lock is a multiprocessing semaphore, which a terminated worker
    # leaks (a warning at exit); a worker's bars are its own, a thread lock will do.
    tqdm.set_lock(threading.RLock())


def parallel_map(fn: Callable[[T], Any], jobs: Sequence[T], workers: int = 1,
                 backend: str = "local", address: str | None = None) -> Iterator[Any]:
    """``fn(job)`` for every job, in completion order.

    Closing the iterator early (or an exception in it, KeyboardInterrupt included)
    terminates the workers (see the module docstring).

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
        yield from _pool_map(fn, jobs, workers)


def _pool_map(fn: Callable[[T], Any], jobs: Sequence[T], workers: int) -> Iterator[Any]:
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                               initializer=_init_worker)
    finished = False
    try:
        for future in as_completed([pool.submit(fn, job) for job in jobs]):
            yield future.result()
        finished = True
    finally:
        if not finished:
            # Python 3.11 has no public way to stop running workers (3.14 adds
            # terminate_workers); the pool's own process table is the one handle.
            for process in list(pool._processes.values()):
                process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)


def _ray_map(fn: Callable[[T], Any], jobs: Sequence[T], workers: int,
             address: str | None) -> Iterator[Any]:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers,
                 include_dashboard=False, log_to_driver=False,
                 runtime_env={"env_vars": {"OMP_NUM_THREADS": "1"}})
    pending: list[Any] = []
    try:
        remote = ray.remote(num_cpus=1)(_apply)  # a function: fn may be a partial
        pending = [remote.remote(fn, job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield from ray.get(done)
    finally:
        for ref in pending:  # stopped early: leave no task running on a cluster
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()


def _apply(fn: Callable[[T], Any], job: T) -> Any:
    return fn(job)


def _keyed(fn: Callable[[T], Any], job: tuple[Hashable, T]) -> tuple[Hashable, Any]:
    key, task = job
    return key, fn(task)


def run_streamed(fn: Callable[[T], Any], tasks: Mapping[tuple[Any, ...], T],
                 stream: RecordStream | None = None, workers: int = 1,
                 backend: str = "local", address: str | None = None,
                 progress: bool = False, unit: str = "task") -> dict[tuple[Any, ...], Any]:
    """``fn(task)`` for every task the stream does not hold yet, each appended to it.

    Args:
        fn: a picklable function of one task, returning its (JSON-serializable) record.
        tasks: key (a tuple of JSON scalars) -> task, in the order the tasks are sent.
        stream: where each record goes as it finishes, and the records already run
            (``stream.done``, skipped); None: one in memory.
        workers: parallel workers, as for :func:`parallel_map`.
        backend: "local" or "ray", as for :func:`parallel_map`.
        address: the Ray cluster's address.
        progress: a progress bar over all tasks (the resumed ones counted done).
        unit: the progress bar's unit.

    Returns:
        key -> record for every task, the streamed ones included, in ``tasks`` order.

    Raises:
        Interrupted: on Ctrl-C (SIGINT), after the workers stopped; the records
            finished until then are in the stream.
    """
    stream = RecordStream() if stream is None else stream
    todo = [(k, t) for k, t in tasks.items() if k not in stream.done]
    try:
        with tqdm(total=len(tasks), initial=len(tasks) - len(todo), unit=unit,
                  disable=not progress, desc=unit + "s") as bar, closing(parallel_map(
                      functools.partial(_keyed, fn), todo, workers, backend,
                      address)) as results:
            for key, record in results:
                stream.append(key, record)
                bar.update(1)
    except KeyboardInterrupt:
        raise Interrupted(sum(k in stream.done for k in tasks), len(tasks), stream.path,
                          unit) from None
    return {k: stream.done[k] for k in tasks}
