"""Where the tasks run: in this process (``workers=1``) or on a Dask cluster, bounded in flight."""

from __future__ import annotations

import contextlib
import logging
import os
import resource
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from ..errors import InputError, ShearsegError, check_int

__all__ = ["WORKER_ENVIRON", "CLUSTER_CONFIG", "local_cluster", "LazyExecutor"]

log = logging.getLogger("shearseg.pipeline")


def _peak_rss_mb() -> float:
    """Peak resident memory of this process, MiB (Linux reports ru_maxrss in KiB)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / 1024.0 if sys.platform != "darwin" else rss / 2**20


def _worker_id() -> str:
    return f"{os.uname().nodename}:{os.getpid()}"


class _InProcess:
    """Runs tasks one after another in this process (``workers=1``, no scheduler)."""

    n_workers = 1

    def scatter(self, obj: Any) -> Any:
        return obj

    def map_unordered(self, fn: Callable[..., Any], jobs: Iterable[tuple[Any, tuple[Any, ...]]]
                      ) -> Iterator[tuple[Any, Any, BaseException | None]]:
        for tag, args in jobs:
            try:
                res = fn(*args)
            except (KeyboardInterrupt, SystemExit):
                raise
            except Exception as exc:  # reported per chunk by the caller
                yield tag, None, exc
            else:
                yield tag, res, None

    def close(self) -> None:
        pass


#: Environment of the worker processes of :func:`local_cluster`: one thread per BLAS/OpenMP
#: library. Dask's default also sets ``MALLOC_TRIM_THRESHOLD_=65536``, which disables glibc's
#: dynamic mmap threshold: every large NumPy temporary (an FFT of a 1280 x 400 frame) is then
#: mmap-ed and unmapped again, and a worker ran NumPy code 2-3 times slower than the driver
#: process on this machine. It is left out.
WORKER_ENVIRON = {"OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}

#: Dask settings of the servers of :func:`local_cluster` (scheduler, nannies, workers) when no
#: dashboard is served: nothing reads what these produce then. Dask's defaults sample the stack
#: of a worker's running task every 10 ms (the statistical profiler: a callback on the worker's
#: event loop, which takes the GIL from the task thread every time), read the process's
#: CPU, memory, disk and network counters every 0.5 s in every server, the workers' memory
#: every 0.1 s (in the worker and its nanny) and time the event loop every 20 ms. On the 2-core
#: machine of the benchmarks an idle worker used 3.4-4.5 % of a core and the driver's scheduler
#: and nannies 4.3-6.8 %, with these settings 0.35-0.44 % and 0.9-1.0 %; while a worker
#: detected, its threads other than the task's used 0.85-3.9 CPU ms a frame, with these
#: settings 0.14-0.41 (load 3-5, docs/pipeline.md). The memory limits are still enforced (each
#: second), and a dashboard (``dashboard=True``) gets Dask's defaults.
CLUSTER_CONFIG = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.tick.interval": "1s",
}

#: Times a task that the cluster cancelled (lost) is submitted before its chunk is reported as
#: failed.
LOST_TASK_ATTEMPTS = 3


def local_cluster(n_workers: int, *, dashboard: bool = False) -> Any:
    """A ``dask.distributed.LocalCluster`` as the pipeline starts it.

    ``n_workers`` processes with one thread each, every server (scheduler, its HTTP server,
    nannies, workers) bound to 127.0.0.1 on a free port, the dashboard only when asked for
    (127.0.0.1 as well; needs bokeh), workers started with :data:`WORKER_ENVIRON` and, without
    a dashboard, every server with :data:`CLUSTER_CONFIG` (no task profiling, slower system
    monitors). Use it to keep one cluster for several runs
    (``analyze(..., scheduler=cluster.scheduler_address)``).

    Parameters
    ----------
    n_workers : int
        Worker processes, >= 1.
    dashboard : bool
        Serve the Dask dashboard (on 127.0.0.1 only).

    Returns
    -------
    distributed.LocalCluster
    """
    import dask
    from distributed import LocalCluster

    n_workers = check_int("n_workers", n_workers, minimum=1)
    # the servers read these when they are created; a nanny hands its copy of the config to its
    # worker process (again when the worker is restarted)
    config: dict[str, Any] = {"distributed.nanny.pre-spawn-environ": dict(WORKER_ENVIRON)}
    if not dashboard:
        config.update(CLUSTER_CONFIG)
    with dask.config.set(config), _sigint_ignored_in_children():
        return LocalCluster(n_workers=int(n_workers), threads_per_worker=1, processes=True,
                            host="127.0.0.1", dashboard_address="127.0.0.1:0",
                            scheduler_kwargs={"dashboard": bool(dashboard)},
                            silence_logs=logging.ERROR)


@contextlib.contextmanager
def _sigint_ignored_in_children() -> Iterator[None]:
    """Start processes that ignore Ctrl-C (SIGINT); the driver's own handler is restored.

    Ctrl-C in a terminal signals the whole foreground process group: every nanny and worker
    printed its own KeyboardInterrupt traceback (68 lines for 2 workers). A process started
    while SIGINT is ignored inherits that, and Python keeps an inherited SIG_IGN for SIGINT;
    the driver stops the cluster itself when it is interrupted.
    """
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def quiet_dask_loggers() -> None:
    """Dask's loggers to WARNING unless the root logger is at DEBUG (``shearseg -vv``).

    Dask logs every connection at INFO with its own handler, about 2,700 lines of a ``-v`` run;
    ``-v`` is shearseg's own debug log.
    """
    if logging.getLogger().getEffectiveLevel() > logging.DEBUG:
        for name in ("distributed", "bokeh", "tornado"):
            if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
                logging.getLogger(name).setLevel(logging.WARNING)


class _Dask:
    """A dask.distributed client, on a new local cluster or an existing scheduler."""

    def __init__(self, workers: int, scheduler: str | None, dashboard: bool,
                 max_in_flight: int | None) -> None:
        from distributed import Client

        quiet_dask_loggers()
        self.cluster = None
        # Not the process's default client: the pipeline submits through self.client only, and
        # a default one would take over dask (and xarray's NetCDF locks) in the user's process,
        # even a client that failed to connect, which stays the default while its exception
        # lives (every later to_netcdf then tried to reach the dead scheduler)
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s", set_as_default=False)
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError(f"scheduler = {scheduler!r}: cannot connect ({exc}); expected "
                                 "the address of a running Dask scheduler, e.g. "
                                 "tcp://host:8786") from exc
        else:
            # every server (scheduler, its HTTP/dashboard server, nannies, workers) binds to
            # 127.0.0.1 on a free port; the dashboard itself only when asked for
            try:
                self.cluster = local_cluster(workers, dashboard=dashboard)
            except RuntimeError as exc:
                raise ShearsegError(
                    f"could not start a local Dask cluster of {workers} workers ({exc}). A "
                    "script that runs with workers > 1 must call shearseg under "
                    "`if __name__ == \"__main__\":` (worker processes import the main module); "
                    "or use workers=1") from exc
            self.client = Client(self.cluster, set_as_default=False)
            if dashboard:
                log.info("dask dashboard (localhost only): %s", self.client.dashboard_link)
        nthreads = sum(self.client.nthreads().values()) or workers
        self.n_workers = nthreads
        self.max_in_flight = max_in_flight or 2 * nthreads

    def scatter(self, obj: Any) -> Any:
        return self.client.scatter(obj, broadcast=True, hash=False)

    def map_unordered(self, fn: Callable[..., Any], jobs: Iterable[tuple[Any, tuple[Any, ...]]]
                      ) -> Iterator[tuple[Any, Any, BaseException | None]]:
        from distributed import as_completed

        it = iter(jobs)
        # future -> (tag, args, attempts so far)
        pending: dict[Any, tuple[Any, tuple[Any, ...], int]] = {}
        ac = as_completed(loop=self.client.loop)  # this client's loop: it is not the default

        def submit(tag: Any, args: tuple[Any, ...], attempt: int) -> None:
            fut = self.client.submit(fn, *args, pure=False)
            pending[fut] = (tag, args, attempt)
            ac.add(fut)

        def submit_next() -> bool:
            try:
                tag, args = next(it)
            except StopIteration:
                return False
            submit(tag, args, 1)
            return True

        for _ in range(self.max_in_flight):
            if not submit_next():
                break
        try:
            for fut in ac:
                tag, args, attempt = pending.pop(fut)
                status = fut.status
                if status == "finished":
                    yield tag, fut.result(), None
                elif status == "error":
                    yield tag, None, fut.exception()
                elif status == "cancelled" and attempt < LOST_TASK_ATTEMPTS:
                    # This loop cancels nothing before it ends, so the scheduler lost the task
                    # (seen once in six runs after a worker died: "cancelled" instead of
                    # rescheduled). A chunk's task writes its part atomically: run it again.
                    log.warning("a task was cancelled by the cluster (attempt %d of %d); "
                                "submitting it again", attempt, LOST_TASK_ATTEMPTS)
                    fut.release()
                    submit(tag, args, attempt + 1)
                    continue
                else:
                    from concurrent.futures import CancelledError

                    yield tag, None, CancelledError(
                        f"task {status} by the cluster, {attempt} time(s)")
                fut.release()
                submit_next()
        finally:
            for fut in pending:
                fut.cancel()

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def _make_executor(workers: int, scheduler: str | None, dashboard: bool,
                   max_in_flight: int | None) -> _InProcess | _Dask:
    workers = check_int("workers", workers, minimum=1)
    if workers == 1 and not scheduler:
        return _InProcess()
    return _Dask(int(workers), scheduler, dashboard, max_in_flight)


def _progress(total: int, initial: int, desc: str, enabled: bool) -> Any:
    """A tqdm bar on stderr; ``enabled`` bars are still off when stderr is not a terminal (a log
    file, a CI job), tqdm's ``disable=None``."""
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="frame", desc=desc,
                file=sys.stderr, disable=None if enabled else True, dynamic_ncols=True,
                smoothing=0.1)


class LazyExecutor:
    """An executor made by ``factory`` when first used: a run with nothing to compute (every
    chunk reused) starts no cluster."""

    def __init__(self, factory: Callable[[], _InProcess | _Dask]) -> None:
        self._factory = factory
        self._ex: _InProcess | _Dask | None = None

    @property
    def started(self) -> bool:
        """Whether the executor (a cluster, maybe) was made."""
        return self._ex is not None

    def _get(self) -> _InProcess | _Dask:
        if self._ex is None:
            self._ex = self._factory()
        return self._ex

    @property
    def n_workers(self) -> int:
        return self._get().n_workers

    def scatter(self, obj: Any) -> Any:
        return self._get().scatter(obj)

    def map_unordered(self, fn: Callable[..., Any], jobs: Iterable[tuple[Any, tuple[Any, ...]]]
                      ) -> Iterator[tuple[Any, Any, BaseException | None]]:
        return self._get().map_unordered(fn, jobs)

    def close(self) -> None:
        if self._ex is not None:
            self._ex.close()
