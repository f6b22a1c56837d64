"""Where a batch's jobs run: in-process, on local processes, or on a Dask cluster.

:class:`Engine` maps a picklable top-level function over items and yields a :class:`Done`
per item as each finishes (in completion order). It schedules nothing itself:

* ``jobs=1``: in this process, one after another.
* ``jobs=N``: a :class:`concurrent.futures.ProcessPoolExecutor` of N processes forked
  from the workers' server (:mod:`underhand_cli.workers`, which has imported numpy, scipy,
  numba and the stages once), each with ``numba_threads`` numba threads (1 by default) and
  one BLAS thread. A worker that dies (killed, out of memory) breaks the pool: the jobs it
  was running are retried once, each alone in a fresh process, so a job that kills its
  worker again is the one reported; the others go on in a new pool.
* ``scheduler="local"``: a Dask ``LocalCluster`` of ``workers`` processes of one thread,
  which its nannies fork from the same server (with Dask imported too);
  ``scheduler=ADDRESS``: an existing Dask scheduler. Dask reschedules the task of a worker
  that died; on the local cluster ``distributed.scheduler.allowed-failures`` is 1, so a job
  is retried once and then reported (a remote scheduler keeps its own setting, Dask's
  default 3). Needs the ``dask`` extra.

A job's own errors are the function's business (the batch jobs return them as results);
an exception that escapes the function is reported in :attr:`Done.error` and the batch goes
on. Leaving the ``with`` block early (Ctrl-C) cancels what has not started and stops the
workers: a local worker turns SIGTERM into ``KeyboardInterrupt``, so its atomic output
files are removed as in a single command.
"""

from __future__ import annotations

import contextlib
import multiprocessing.context
import os
import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from types import TracebackType
from typing import Any

from underhand_cli import workers
from underhand_cli.errors import UsageError

__all__ = ["Done", "Engine", "EngineSpec", "map_ordered", "peak_rss_mib"]

#: How to start Dask: the extra to install.
DASK_HINT = "pip install 'underhand[dask]'"


@dataclass(frozen=True)
class EngineSpec:
    """Which engine, and its size.

    Attributes:
        jobs: Local processes (1: in this process). Ignored with ``scheduler``.
        scheduler: ``"local"`` (a Dask LocalCluster) or a Dask scheduler address, or None.
        workers: Workers of the LocalCluster (default ``jobs`` if above 1, else the cores).
        numba_threads: numba threads per worker process (in-process runs keep numba's own
            setting: all cores).
    """

    jobs: int = 1
    scheduler: str | None = None
    workers: int | None = None
    numba_threads: int = 1

    def validate(self) -> None:
        """Refuse a count below 1."""
        if self.jobs < 1:
            raise UsageError(f"--jobs must be at least 1, found {self.jobs}")
        if self.workers is not None and self.workers < 1:
            raise UsageError(f"--workers must be at least 1, found {self.workers}")
        if self.numba_threads < 1:
            raise UsageError(f"--numba-threads must be at least 1, found {self.numba_threads}")

    @property
    def name(self) -> str:
        """``serial``, ``processes`` or ``dask``."""
        if self.scheduler is not None:
            return "dask"
        return "serial" if self.jobs == 1 else "processes"


@dataclass(frozen=True)
class Done:
    """One finished item.

    Attributes:
        index: Its place in the items given to :meth:`Engine.map`.
        value: What the function returned (None if it raised or its worker died).
        error: None, or one line: the exception that escaped, or the worker's death.
        attempts: Runs started for it (2 after a retry).
        seconds: Wall time of the last attempt inside the worker, s (None if it died).
        peak_rss_mib: Peak resident memory of the worker process after the job, MiB.
        worker: ``host:pid`` of the worker that ran it.
    """

    index: int
    value: Any
    error: str | None
    attempts: int
    seconds: float | None
    peak_rss_mib: float | None
    worker: str | None


def peak_rss_mib() -> float:
    """Peak resident memory of this process so far, MiB (``ru_maxrss``)."""
    import resource

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1 << 20) if sys.platform == "darwin" else rss / 1024


def _call(fn: Callable[[Any], Any], item: Any, numba_threads: int | None) -> dict[str, Any]:
    """Run ``fn(item)`` in a worker; what it returned or raised, its time and the RSS."""
    import socket

    if numba_threads is not None:
        import numba

        numba.set_num_threads(min(numba_threads, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    value: Any = None
    error = None
    try:
        value = fn(item)
    except Exception as err:  # a bug in one job must not end the batch
        error = f"{type(err).__name__}: {err}"
    out = {
        "value": value,
        "error": error,
        "seconds": time.perf_counter() - t0,
        "peak_rss_mib": peak_rss_mib(),
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    _release_memory()
    return out


def _release_memory() -> None:
    """Hand the memory a finished job freed back to the system, so that the next job on
    this worker starts from the same footprint (glibc keeps freed heap pages, split over
    one arena per thread, and a Dask worker's jobs run on a thread of their own: without
    this, a worker's peak grew by about 5 MiB over its first four jobs). No
    ``gc.collect()``: it found nothing to collect after a job and took 65 ms."""
    if sys.platform.startswith("linux"):
        import ctypes

        with contextlib.suppress(OSError, AttributeError):  # not glibc
            ctypes.CDLL("libc.so.6").malloc_trim(0)


@contextlib.contextmanager
def _workers_skip_main() -> Iterator[None]:
    """Start workers (local processes, a LocalCluster's) without this ``__main__``.

    A new worker, forked from the server or spawned, runs its parent's main script before
    its first job (as ``__mp_main__``): for the ``underhand`` console script that imports the
    whole CLI, typer, rich and every command (0.6-0.75 s on this machine). The batch's job
    functions are importable by name, so their workers need no ``__main__``, and
    multiprocessing skips it when ``__main__`` has no ``__file__``. A function of the script
    itself (a benchmark's trial) does need it: :func:`_pool_context` keeps it for those, and
    Dask pickles such a function by value. Only a script's ``__main__`` is touched
    (``python -m`` and pytest have a ``__spec__``, which multiprocessing imports by name or
    skips), and only while workers start.
    """
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if main is None or path is None or getattr(main, "__spec__", None) is not None:
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


class _LeanProcess(multiprocessing.context.ForkServerProcess):
    """A worker forked from the server (:mod:`underhand_cli.workers`) that starts without
    this ``__main__`` (:func:`_workers_skip_main`)."""

    def start(self) -> None:
        with _workers_skip_main():
            super().start()


class _LeanContext(multiprocessing.context.ForkServerContext):
    """The local pool's context: workers forked from the server, without ``__main__``."""

    Process = _LeanProcess


def _pool_context(fn: Callable[[Any], Any]) -> multiprocessing.context.BaseContext:
    """Where the local pool's workers come from: the server (:mod:`underhand_cli.workers`,
    started here unless it runs) or, without forkserver, spawned. A function of this
    ``__main__`` (a script's own, as the benchmarks' trials) needs the script in the
    workers; any other is imported by name."""
    workers.ensure_server(workers.WORKER_MODULES)
    if workers.START_METHOD != "forkserver":
        return multiprocessing.get_context(workers.START_METHOD)
    if getattr(fn, "__module__", None) == "__main__":
        return multiprocessing.get_context("forkserver")
    return _LeanContext()


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _init_worker(numba_threads: int) -> None:
    """A local worker: Ctrl-C is the parent's to handle (it stops the workers with SIGTERM,
    which unwinds the job like Ctrl-C). numba's thread count is set per job by
    :func:`_call` with ``numba.set_num_threads``: changing ``NUMBA_NUM_THREADS`` here, after
    numba was imported, made the first compilation in a worker (a cold cache) fail with
    "Cannot set NUMBA_NUM_THREADS to a different value once the threads have been launched"."""
    del numba_threads
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _interrupt)


def _done(index: int, attempts: int, out: dict[str, Any]) -> Done:
    return Done(
        index=index,
        value=out["value"],
        error=out["error"],
        attempts=attempts,
        seconds=out["seconds"],
        peak_rss_mib=out["peak_rss_mib"],
        worker=out["worker"],
    )


def _died(index: int, attempts: int, why: str) -> Done:
    return Done(index, None, why, attempts, None, None, None)


class Engine:
    """Use as ``with Engine(spec) as engine: for done in engine.map(fn, items): ...``."""

    def __init__(self, spec: EngineSpec) -> None:
        spec.validate()
        self.spec = spec
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._cluster: Any = None
        self._futures: list[Any] = []

    # -- lifetime ------------------------------------------------------------------------

    def __enter__(self) -> Engine:
        if self.spec.scheduler is not None:
            self._start_dask()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._stop_pool(kill=exc_type is not None)
        if self._client is not None:
            if exc_type is not None and self._futures:
                self._client.cancel(self._futures, force=True)
            self._client.close()
            if self._cluster is not None:
                self._cluster.close()

    @property
    def workers(self) -> int:
        """How many jobs run at once."""
        if self._client is not None:
            return max(1, sum(self._client.nthreads().values()))
        return self.spec.jobs

    def _start_dask(self) -> None:
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise UsageError(f"--scheduler needs Dask distributed: {DASK_HINT}") from None
        if self.spec.scheduler == "local":
            n = self.spec.workers or (self.spec.jobs if self.spec.jobs > 1 else os.cpu_count())
            # The workers' statistical profiler samples every thread's stack 100 times a
            # second, for the dashboard, which a batch run does not start.
            # Dask sets MALLOC_TRIM_THRESHOLD_ in its workers (to give memory back sooner);
            # setting it turns off glibc's adaptive mmap threshold, so that every array of
            # over 128 KiB was mapped and unmapped anew: a job ran 25% slower than in a
            # local process. Memory is handed back after each job instead (_call).
            # The event-loop tick (every 20 ms) and the system monitor (every 500 ms) wake each
            # worker's event loop, which then takes the GIL from the job's thread: at 1 s and
            # 5 s a Model O job ran about 4% faster beside another (8 jobs, 3 interleaved
            # rounds: 2.54 against 2.64 s). Neither feeds anything a batch uses. The memory
            # monitors of the worker and of its nanny (every 100 ms each) likewise: at 1 s
            # they still pause or restart a worker whose memory runs away.
            # A worker holds one job at a time (saturation 1.0, not 1.1, which queues a
            # second on it): the next job goes to whichever worker frees first, as in
            # --jobs N, so a slow job at the end does not hold a queued one behind it.
            # The nannies fork the workers from the server (underhand_cli.workers), which
            # has imported Dask and what a job needs, instead of spawning each.
            config = {
                "distributed.worker.multiprocessing-method": workers.START_METHOD,
                "distributed.scheduler.allowed-failures": 1,
                "distributed.worker.profile.enabled": False,
                "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
                "distributed.admin.tick.interval": "1s",
                "distributed.admin.system-monitor.interval": "5s",
                "distributed.worker.memory.monitor-interval": "1s",
                "distributed.scheduler.worker-saturation": 1.0,
            }
            workers.ensure_server(workers.WORKER_MODULES + workers.DASK_MODULES)
            with dask.config.set(config), _workers_skip_main():
                self._cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    # No NUMBA_NUM_THREADS in the workers' environment: numba reads it again
                    # whenever it compiles, and a value other than the one its threads were
                    # launched with fails that compilation (a cold cache failed every job);
                    # the thread count is set per job by _call instead.
                )
                self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(self.spec.scheduler, timeout="10s")
            except (OSError, TimeoutError) as err:
                raise UsageError(
                    f"--scheduler: cannot reach {self.spec.scheduler}: {err}"
                ) from None

    def _stop_pool(self, *, kill: bool) -> None:
        pool, self._pool = self._pool, None
        if pool is None:
            return
        if kill:
            procs = list(getattr(pool, "_processes", {}).values())
            pool.shutdown(wait=False, cancel_futures=True)
            for p in procs:  # SIGTERM: the job unwinds (atomic files removed), then exits
                if p.is_alive():
                    p.terminate()
            for p in procs:
                p.join(timeout=30)
        else:
            pool.shutdown(wait=True)

    # -- mapping -------------------------------------------------------------------------

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Done]:
        """Run ``fn`` over ``items``; yield each :class:`Done` as it finishes."""
        if self._client is not None:
            yield from self._map_dask(fn, items)
        elif self.spec.jobs == 1:
            for i, item in enumerate(items):
                yield _done(i, 1, _call(fn, item, None))
        else:
            yield from self._map_processes(fn, items)

    def _new_pool(self, fn: Callable[[Any], Any], n: int) -> ProcessPoolExecutor:
        self._stop_pool(kill=False)
        self._pool = ProcessPoolExecutor(
            max_workers=n,
            mp_context=_pool_context(fn),
            initializer=_init_worker,
            initargs=(self.spec.numba_threads,),
        )
        return self._pool

    def _map_processes(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Done]:
        threads = self.spec.numba_threads
        pending = list(range(len(items)))[::-1]  # a stack: pop() takes the first
        suspects: list[int] = []
        while pending:
            pool = self._new_pool(fn, min(self.spec.jobs, len(pending)))
            running: dict[Future[dict[str, Any]], int] = {}
            broken = False
            while (pending or running) and not broken:
                while pending and len(running) < self.spec.jobs:
                    i = pending.pop()
                    running[pool.submit(_call, fn, items[i], threads)] = i
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for f in finished:
                    i = running.pop(f)
                    try:
                        yield _done(i, 1, f.result())
                    except BrokenProcessPool:
                        broken = True
                        suspects.append(i)
            if broken:  # the jobs in flight: suspects; the rest go on in a new pool
                suspects.extend(running.values())
        self._stop_pool(kill=False)
        for i in sorted(set(suspects)):  # each alone, so only a job that kills again fails
            pool = self._new_pool(fn, 1)
            try:
                yield _done(i, 2, pool.submit(_call, fn, items[i], threads).result())
            except BrokenProcessPool:
                yield _died(i, 2, "its worker process died twice (killed or out of memory)")
        self._stop_pool(kill=False)

    def _map_dask(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Done]:
        from distributed import as_completed

        futures = self._client.map(
            _call,
            [fn] * len(items),
            list(items),
            [self.spec.numba_threads] * len(items),
            pure=False,
        )
        self._futures = futures
        index = {f.key: i for i, f in enumerate(futures)}
        for f in as_completed(futures):
            i = index[f.key]
            try:
                out = f.result()
            except Exception as err:  # KilledWorker: died past the allowed failures
                yield _died(i, 2, f"its Dask worker died ({type(err).__name__}: {err})")
            else:
                yield _done(i, 1, out)
            f.release()


def map_ordered(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    spec: EngineSpec,
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """``[fn(x) for x in items]`` on the engine of ``spec`` (the benchmarks' trials).

    ``on_result(index, value)`` is called as each finishes. Raises ``RuntimeError`` naming
    the item if a call raised or its worker died twice.
    """
    out: list[Any] = [None] * len(items)
    with Engine(spec) as engine:
        for done in engine.map(fn, items):
            if done.error is not None:
                raise RuntimeError(f"item {done.index}: {done.error}")
            out[done.index] = done.value
            if on_result is not None:
                on_result(done.index, done.value)
    return out
