"""A supervised pool of planning worker processes.

``concurrent.futures`` marks a whole ``ProcessPoolExecutor`` broken when one
worker dies (OOM kill, segfault in a native library, SIGKILL), and every later
``submit`` fails. This wrapper notices, answers the requests that were in
flight with :class:`WorkerDied` (a JSON 503 with ``Retry-After``), and builds
a fresh pool. ``/health`` reads :attr:`PlanningPool.state`.

Workers also guard themselves: each caps its own address space (the
``worker_memory_mb`` setting) and exits when the server process that started
it is gone, so a killed server leaves no orphans.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.maps.model import MapLimits

__all__ = ["ClusterPool", "PlanningPool", "WorkerDied", "guard_worker"]

log = logging.getLogger("trailerplan.service")

# How often an orphaned worker looks for its parent (s).
_PARENT_POLL_S = 0.5


class WorkerDied(RuntimeError):
    """The worker running a request died; the pool is being rebuilt. Retry shortly."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(_PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(0)  # the server is gone: nobody will read our result


def guard_worker(memory_mb: int | None, parent: int) -> None:
    """In a fresh worker: cap its address space and make it exit when ``parent`` is gone."""
    if memory_mb:
        import resource

        cap = memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    if os.getppid() != parent:
        os._exit(0)  # the server died while this worker was still starting
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()


def _init(limits: MapLimits, memory_mb: int | None, parent: int) -> None:
    from trailerplan.fleet.jobs import init_worker
    from trailerplan.planner.plan import warm_up

    guard_worker(memory_mb, parent)
    init_worker(limits)
    # Build the compiled kernels now, so that no request pays for them (about 9 s after
    # an install, then a fraction of a second from numba's cache). A worker whose
    # warm-up fails still serves: the kernels are built on first use instead.
    try:
        log.info("worker %d warmed up in %.2f s", os.getpid(), warm_up())
    except Exception:  # pragma: no cover - the warm-up plan is a fixed, tiny one
        log.exception("worker %d: warm-up failed", os.getpid())


class PlanningPool:
    """A process pool that replaces itself when a worker dies.

    Args:
        workers: Worker processes.
        limits: Map limits each worker applies.
        memory_mb: Address-space cap per worker (MiB), or ``None`` for none.
    """

    def __init__(self, workers: int, limits: MapLimits, memory_mb: int | None):
        self.workers = workers
        self._limits = limits
        self._memory_mb = memory_mb
        self._ctx = multiprocessing.get_context("spawn")
        self.restarts = 0
        self._rebuilding = False
        self._pool = self._new()

    def _new(self) -> ProcessPoolExecutor:
        pool = ProcessPoolExecutor(
            self.workers,
            mp_context=self._ctx,
            initializer=_init,
            initargs=(self._limits, self._memory_mb, os.getpid()),
        )
        for _ in range(self.workers):  # start the workers now, not on the first requests
            pool.submit(int)
        return pool

    @property
    def state(self) -> str:
        """``ok``, or ``rebuilding`` while a broken pool is being replaced."""
        return "rebuilding" if self._rebuilding else "ok"

    def pids(self) -> list[int]:
        """Process ids of the live workers (for operators and for crash tests)."""
        procs = getattr(self._pool, "_processes", None) or {}
        return sorted(int(p) for p in procs)

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn(*args)`` in a worker and await its result.

        Raises:
            WorkerDied: the worker died (the pool is rebuilt before this returns).
            InvalidRequestError: the request needed more memory than the worker's cap.
        """
        pool = self._pool
        try:
            return await asyncio.wrap_future(pool.submit(fn, *args))
        except BrokenProcessPool:
            await self._replace(pool)
            raise WorkerDied("the planning worker died while running this request; retry") from None
        except MemoryError:
            # The worker's address-space cap stopped this request; the worker itself lives on.
            raise InvalidRequestError(
                f"needs more memory than a worker may use ({self._memory_mb} MiB: "
                "TRAILERPLAN_WORKER_MEMORY_MB)",
                field="body",
            ) from None

    async def _replace(self, broken: ProcessPoolExecutor) -> None:
        if broken is not self._pool or self._rebuilding:
            return  # another request already replaced it
        self._rebuilding = True
        self.restarts += 1
        log.error("planning pool broken (a worker died); rebuilding (restart %d)", self.restarts)
        try:
            broken.shutdown(wait=False, cancel_futures=True)
            fresh = self._new()
            # Start the workers now, off the event loop, so the next request finds them ready.
            await asyncio.get_running_loop().run_in_executor(None, lambda: fresh.submit(int).result())
            self._pool = fresh
        finally:
            self._rebuilding = False

    def shutdown(self) -> None:
        """Stop every worker."""
        self._pool.shutdown(wait=False, cancel_futures=True)


class ClusterPool:
    """The pool's interface over a Dask distributed scheduler (``TRAILERPLAN_CLUSTER``).

    The same worker functions run on the cluster's workers, so the same seeds
    give the same plans. What does not cross the network: the cancel event and
    the progress box (manager proxies of this server), so a job on a cluster
    reports no progress and runs to its time limit when cancelled; its result
    is then dropped.
    """

    workers = 0
    restarts = 0
    state = "ok"

    def __init__(self, address: str):
        from distributed import Client

        self.address = address
        self._client = Client(address, timeout=30, set_as_default=False)

    def pids(self) -> list[int]:
        """The cluster's workers are not this machine's processes: none to list."""
        return []

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run ``fn(*args)`` on a cluster worker and await its result.

        Raises:
            WorkerDied: the cluster lost the task's worker.
        """
        local = tuple(None if type(a).__module__.startswith("multiprocessing") else a for a in args)
        future = self._client.submit(fn, *local, pure=False)
        try:
            return await asyncio.to_thread(future.result)
        except MemoryError:
            raise InvalidRequestError("needs more memory than a cluster worker has", field="body") from None
        except Exception as exc:
            if type(exc).__name__ in ("KilledWorker", "CommClosedError", "CancelledError"):
                raise WorkerDied(f"the cluster lost the worker running this request ({exc}); retry") from None
            raise

    def shutdown(self) -> None:
        """Close the connection to the scheduler (the cluster stays up)."""
        self._client.close()
