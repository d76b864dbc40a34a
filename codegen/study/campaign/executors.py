"""Where chunks run: one ``concurrent.futures`` interface over this process, local processes, or Dask.

:func:`open_executor` yields a :class:`ChunkExecutor`: a
``concurrent.futures.Executor`` (``submit`` returns a
``concurrent.futures.Future``) plus the number of workers and a ``share``
hook for large read-only arguments.

- ``local`` with one worker: an in-process executor (no pickling; the
  serial reference of the benchmark and of the tests).
- ``local`` with N > 1 workers: ``ProcessPoolExecutor`` of N processes
  started by a fork server that has imported the campaign modules (fast
  start, no fork of a threaded parent).
- ``dask``: ``dask.distributed``: ``Client(scheduler)`` for an address
  (``tcp://host:8786``), else a ``LocalCluster`` of N single-threaded
  worker processes on the loopback interface, no dashboard. Chunks go
  through the client's ``concurrent.futures`` executor with 2 retries (a
  worker lost mid-chunk is Dask's to recover); the plan is scattered to the
  workers once. Dask does the scheduling, retries and data movement; the
  results come back to this process, which writes them.

Single-threaded workers: the simulator's compiled kernels hold the GIL, so
threads in one process would not step chunks in parallel.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from codegen.base.errors import CodegenError
from codegen.base.limits import check_flag

__all__ = ["EXECUTORS", "ExecutorError", "InlineExecutor", "ChunkExecutor", "check_options", "open_executor",
           "default_workers"]

EXECUTORS = ("local", "dask")


class ExecutorError(CodegenError):
    """An executor cannot be started or reached."""


class InlineExecutor(cf.Executor):
    """Runs each call at ``submit``, in this process; the future is done when returned."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller through the future, as a pool would
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            fut.set_exception(exc)
        return fut


@dataclass
class ChunkExecutor:
    """An executor, how many chunks it runs at once, and how to ship a large shared argument."""

    executor: cf.Executor
    workers: int
    description: str
    share: Callable[[Any], Any] = field(default=lambda obj: obj)


def default_workers() -> int:
    """The cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def check_options(kind: str, workers: int | None, scheduler: str | None) -> int:
    """The number of workers for these options (checked before any work).

    Raises
    ------
    ExecutorError
        An unknown executor, a bad or too large worker count, a scheduler without Dask.
    """
    if kind not in EXECUTORS:
        raise ExecutorError(f"--executor: must be one of {', '.join(EXECUTORS)} (got {kind!r})")
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ExecutorError(f"--workers: must be an integer >= 1 (got {workers!r})")
        check_flag("--workers", workers, "campaign --workers")
    if scheduler is not None and kind != "dask":
        raise ExecutorError("--scheduler: only with --executor dask")
    return default_workers() if workers is None else workers


@contextmanager
def open_executor(kind: str = "local", workers: int | None = None, scheduler: str | None = None,
                  ) -> Iterator[ChunkExecutor]:
    """Start the executor; shut it down (and a cluster it started) on leaving.

    Parameters
    ----------
    kind : {"local", "dask"}
    workers : int, optional
        Local processes, or the workers of the LocalCluster started when
        ``scheduler`` is None (default: the cores available). With a
        scheduler address the cluster's own workers run the chunks.
    scheduler : str, optional
        Address of a running ``dask.distributed`` scheduler.

    Raises
    ------
    ExecutorError
        Bad options, dask.distributed missing, or a scheduler that cannot be reached.
    """
    n = check_options(kind, workers, scheduler)
    if kind == "local":
        if n == 1:
            yield ChunkExecutor(InlineExecutor(), 1, "this process")
            return
        ctx = multiprocessing.get_context("forkserver")
        # _worker first: it limits BLAS to one thread before numpy loads; then what every chunk imports.
        ctx.set_forkserver_preload(["codegen.study.campaign._worker", "codegen.study.campaign.chunks", "codegen.study.campaign.results",
                                    "pyarrow.parquet", "codegen.model.plant", "codegen.model.simulator"])
        pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx)
        try:
            yield ChunkExecutor(pool, n, f"{n} local processes")
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise ExecutorError("--executor dask: needs dask.distributed (pip install 'dask[distributed]')") from None
    cluster = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1", preload=["codegen.study.campaign.chunks"])
            client = Client(cluster)
            what = f"a Dask LocalCluster of {n} workers"
        else:
            client = Client(scheduler, timeout="10s")
            n = max(1, sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values()))
            what = f"the Dask scheduler {scheduler} ({n} worker threads)"
    except (OSError, TimeoutError, ValueError) as exc:
        if cluster is not None:
            cluster.close()
        where = f"--scheduler {scheduler}" if scheduler else "--executor dask"
        raise ExecutorError(f"{where}: cannot start or reach the cluster: {' '.join(str(exc).split())}") from None
    try:
        def share(obj):
            return client.scatter(obj, broadcast=True, hash=False)

        yield ChunkExecutor(client.get_executor(pure=False, retries=2), n, what, share=share)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
