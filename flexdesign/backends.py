"""Backends of the batch engine: where its tasks run -- serially, on local processes or on Dask.

A backend evaluates tasks (picklable callables' arguments, e.g. a chunk of runs of
``flexdesign.batch.run_chunk``) and yields ``(position, result)`` as they finish.
:meth:`SerialBackend.map` also takes ``more``: a callback that, given a finished task's position
and result, returns further ``(task, key)`` pairs, submitted at once (positions continue after the
tasks given), so that a study can start the work a result calls for while the rest still runs
(:func:`flexdesign.batch.run_staged`).  A result never depends on the backend.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .errors import ParameterError
from .schema import FieldInfo, check

__all__ = ["SerialBackend", "ProcessBackend", "DaskBackend", "make_backend", "SCHEDULER_TIMEOUT_S"]

#: More tasks a finished one calls for: ``more(position, result) -> [(task, key), ...]``.
More = Callable[[int, Any], Sequence[tuple[Any, str]]]
#: The rules of a backend's workers and of its kind (``--workers``, ``--backend``).
_WORKERS = FieldInfo("", "parallel workers", "count")
_BACKEND = FieldInfo("", "a Dask cluster or a local process pool", "choice",
                     choices=("dask", "processes"))


class SerialBackend:
    """Evaluate chunks one after the other in this process."""

    workers = 1
    description = "serial"

    def map(self, fn: Callable, tasks: Sequence[Any], keys: Sequence[str],
            more: More | None = None) -> Iterator[tuple[int, Any]]:
        """Yield ``(task position, result)`` as tasks finish; the tasks ``more`` returns for a
        finished one (module docstring) are queued after those given."""
        queue = list(tasks)
        for i, task in enumerate(queue):  # grows while it is walked: the tasks more returns
            result = fn(task)
            if more is not None:
                queue += [t for t, _ in more(i, result)]
            yield i, result

    def close(self) -> None:
        """Nothing to release."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _worker_pid(pause: float) -> int:
    time.sleep(pause)
    return os.getpid()


class ProcessBackend(SerialBackend):
    """Chunks on local worker processes (``concurrent.futures.ProcessPoolExecutor``, spawned).

    The pool is kept between batches (:func:`flexdesign.batch.run_batch` calls: workers keep
    their compiled loops); a pool broken by a dying worker is restarted and the chunks that had
    not finished are resubmitted (at most ``restarts`` times).
    """

    def __init__(self, workers: int, *, restarts: int = 3) -> None:
        check("workers", _WORKERS, workers)
        self.workers = workers
        self.restarts = restarts
        self.description = f"{workers} local processes"
        self._pool = None

    def _executor(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        if self._pool is None:
            # one BLAS/OpenMP thread per worker (as Dask's nanny does): the workers are the
            # parallelism; a multi-threaded BLAS in each would oversubscribe the cores
            saved = {k: os.environ.get(k) for k in _THREAD_VARS}
            os.environ.update(dict.fromkeys(_THREAD_VARS, "1"))
            try:
                self._pool = ProcessPoolExecutor(self.workers,
                                                 mp_context=multiprocessing.get_context("spawn"))
                # start every worker now (the pool spawns them on demand): otherwise the first one
                # up takes the first chunks while the others are still importing
                pids: set[int] = set()
                for _ in range(50):
                    pids |= set(self._pool.map(_worker_pid, [0.2] * self.workers))
                    if len(pids) >= self.workers:
                        break
            finally:
                for k, v in saved.items():
                    if v is None:
                        os.environ.pop(k, None)
                    else:
                        os.environ[k] = v
        return self._pool

    def map(self, fn: Callable, tasks: Sequence[Any], keys: Sequence[str],
            more: More | None = None) -> Iterator[tuple[int, Any]]:
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        queue = list(tasks)
        pending = set(range(len(queue)))
        restarts = 0
        while pending:
            pool = self._executor()
            futures = {pool.submit(fn, queue[i]): i for i in sorted(pending)}
            try:
                while futures:
                    done, _ = wait(futures, return_when=FIRST_COMPLETED)
                    for fut in sorted(done, key=futures.get):
                        i = futures.pop(fut)
                        result = fut.result()
                        pending.discard(i)
                        for task, _ in (() if more is None else more(i, result)):
                            queue.append(task)
                            pending.add(len(queue) - 1)
                            futures[pool.submit(fn, task)] = len(queue) - 1
                        yield i, result
            except BrokenProcessPool:
                restarts += 1
                self._pool = None
                if restarts > self.restarts:
                    raise
                print(f"flexdesign batch: a worker process died; restarting the pool and "
                      f"resubmitting {len(pending)} chunk(s)", file=sys.stderr)

    def close(self) -> None:
        """Shut the worker processes down."""
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None


#: Seconds a Dask scheduler given by its address has to answer before the study is refused.
SCHEDULER_TIMEOUT_S = 10.0


def _scheduler_address(address: Any) -> str:
    """``address`` checked to be a Dask scheduler's ``tcp://host:port`` (or ``host:port``; the
    schemes tls, ws, wss, ucx too), else a ParameterError naming --scheduler and that form."""
    from distributed.comm import registry
    from distributed.comm.addressing import parse_address, parse_host_port

    form = "expected a Dask scheduler address tcp://host:port (e.g. tcp://127.0.0.1:8786)"
    if not isinstance(address, str):
        raise ParameterError(f"--scheduler: {form}, got {address!r}")
    try:
        scheme, location = parse_address(address, strict=False)
        host, port = parse_host_port(location)
    except ValueError as exc:
        raise ParameterError(f"--scheduler: {form}, got {address!r} ({exc})") from None
    if scheme not in registry.backends or scheme == "inproc":
        raise ParameterError(f"--scheduler: {form}, got {address!r} (unknown scheme {scheme!r})")
    if not host or not 1 <= port <= 65535:
        raise ParameterError(f"--scheduler: {form}, got {address!r} "
                             + ("(no host)" if not host else f"(port {port} is not 1..65535)"))
    return address


#: Dask settings of a LocalCluster (its scheduler, nannies and workers): no statistical profiler,
#: and a slow system monitor, event-loop tick (20 ms by default) and memory monitor (100 ms): each
#: wake-up takes the GIL from the worker's running chunk; at 1 s the 524 chunks of a default
#: ``tune --budget 120``, replayed on 2 workers, cost the workers' other threads 2 s instead of
#: 3 s and the scheduler's process 3.8 s instead of 4.8-5.2 s.
_QUIET_WORKERS = {"distributed.worker.profile.enabled": False,
                  "distributed.admin.system-monitor.interval": "5s",
                  "distributed.admin.tick.interval": "1s",
                  "distributed.worker.memory.monitor-interval": "1s"}


def _worker_environ() -> dict[str, Any]:
    """The environment a LocalCluster's nanny gives its workers: Dask's own, single-threaded
    BLAS/OpenMP kept, without its ``MALLOC_TRIM_THRESHOLD_`` (64 kB).

    With that threshold glibc hands freed heap back to the OS after nearly every run's arrays, and
    the next run faults it in again: the 524 chunks of a default ``tune --budget 120``, replayed on
    2 workers, cost the workers 7.5 s of system time with it and 1.8 s without, and the chunks'
    own CPU time 8-15 % more (the process pool never set it).
    """
    import dask

    environ = dict(dask.config.get("distributed.nanny.pre-spawn-environ", {}))
    environ.pop("MALLOC_TRIM_THRESHOLD_", None)
    return environ


class DaskBackend(SerialBackend):
    """Chunks on a Dask cluster: a ``LocalCluster`` of ``workers`` single-threaded processes, or
    the existing scheduler at ``address`` (its workers need ``flexdesign`` importable).

    A worker that dies mid-chunk costs only that chunk: the scheduler reschedules it on another
    worker; chunks that raise are retried ``retries`` times.
    """

    def __init__(self, *, workers: int | None = None, address: str | None = None,
                 retries: int = 2) -> None:
        import dask
        from dask.distributed import Client, LocalCluster

        if (workers is None) == (address is None):
            raise ParameterError("dask backend: give either workers or a scheduler address")
        self.cluster = None
        if address is None:
            check("workers", _WORKERS, workers)
            # the workers' statistical profiler (a stack sample every 10 ms) and a system monitor
            # twice a second cost 10-20 % of a compiled loop's throughput on two cores; a study's
            # workers need neither (measured with benchmarks/batch.py)
            # no dashboard; the scheduler's HTTP server (health routes) on a free port, not 8787:
            # a second cluster on the machine would warn "Port 8787 is already in use"
            with dask.config.set({**_QUIET_WORKERS,
                                  "distributed.nanny.pre-spawn-environ": _worker_environ()}):
                self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1,
                                            processes=True, dashboard_address=None,
                                            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            self.client = Client(self.cluster)
            self.description = f"Dask LocalCluster, {workers} workers"
        else:
            address = _scheduler_address(address)
            try:
                self.client = Client(address, timeout=f"{SCHEDULER_TIMEOUT_S:g}s")
            except (OSError, TimeoutError) as exc:
                raise ParameterError(f"--scheduler: no Dask scheduler answered at {address} within "
                                     f"{SCHEDULER_TIMEOUT_S:g} s: is one running there (dask "
                                     f"scheduler) and reachable? ({exc})") from None
            self.description = f"Dask scheduler {address}"
        self.workers = max(1, sum(self.client.nthreads().values()))
        self.retries = retries

    def map(self, fn: Callable, tasks: Sequence[Any], keys: Sequence[str],
            more: More | None = None) -> Iterator[tuple[int, Any]]:
        from dask.distributed import as_completed

        position: dict[str, int] = {}

        def submit(task: Any, key: str):
            fut = self.client.submit(fn, task, key=key, retries=self.retries)
            position[fut.key] = len(position)
            return fut

        running = as_completed([submit(t, k) for t, k in zip(tasks, keys, strict=True)],
                               with_results=True)
        for fut, result in running:  # as_completed takes futures added while it is walked
            i = position[fut.key]
            for task, key in (() if more is None else more(i, result)):
                running.add(submit(task, key))
            yield i, result
            fut.release()

    def close(self) -> None:
        """Close the client (and the LocalCluster it started)."""
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_backend(*, workers: int | None = None, scheduler: str | None = None,
                 dask: bool | None = None, backend: str | None = None):
    """The backend a command line asks for: serial (no workers), local processes (``workers``
    with ``backend="processes"`` or ``dask=False``), a Dask LocalCluster (``workers`` with
    ``backend="dask"``, the command line's default, or ``dask=True``) or a Dask scheduler
    (``scheduler``).

    Raises
    ------
    ParameterError
        Naming the options (``--workers`` ...): both workers and a scheduler, or a backend
        without workers.
    """
    if scheduler is not None and workers is not None:
        raise ParameterError("--workers, --scheduler: give one of them")
    if backend is not None:
        if workers is None:
            raise ParameterError(f"--backend {backend}: needs --workers N")
        check("--backend", _BACKEND, backend)
        dask = backend == "dask"
    if scheduler is not None:
        return DaskBackend(address=scheduler)
    if workers is None or workers == 1 and not dask:
        return SerialBackend()
    return DaskBackend(workers=workers) if dask else ProcessBackend(workers)
