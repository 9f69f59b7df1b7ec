"""A supervised pool of planning worker processes, each watched on its own.

The pool used to be a ``concurrent.futures.ProcessPoolExecutor``, which marks
the whole pool broken when one worker dies (OOM kill, segfault in a native
library, SIGKILL): every request in flight failed with it, those on the other
workers and those not yet started too, and nothing ran until all workers were
rebuilt (measured: two of two plans in flight got 503, 6 of 8 batch missions
were lost, and the next plan succeeded 4.0-6.7 s after the kill).

Here each worker is a process with its own pipe, driven by its own thread in
the server. A request goes to the next free worker; the worker says
``started`` when it has it, then sends the result. When a worker dies, its
thread knows exactly what it held: a request it had started fails with
:class:`WorkerDied` (a JSON 503 with ``Retry-After``: that request may be what
killed it, so it is not run again), a request it had not started goes back to
the front of the queue, and only that worker is replaced. The others go on
with what they have. Requests wait in one queue in two classes, requests
first and batch missions (``background``) after them, so that a plan waits at
most for a worker to finish what it has, never behind a batch.

Workers also guard themselves: each caps its own address space (the
``worker_memory_mb`` setting) and exits when the server process that started
it is gone, so a killed server leaves no orphans. ``/health`` reads
:attr:`PlanningPool.state`.

A request's cancel flag and progress travel over the same pipe (a
:class:`Control` among its arguments): the server sends ``cancel`` to the
worker running it, and the worker sends ``progress`` messages back while it
runs. They used to go through a ``multiprocessing`` Manager, one more process
of about 140 MB that each server kept and that outlived a killed server.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import itertools
import logging
import multiprocessing
import os
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.maps.model import MapLimits

__all__ = ["ClusterPool", "Control", "PlanningPool", "WorkerDied", "guard_worker"]

log = logging.getLogger("trailerplan.service")

# How often an orphaned worker looks for its parent (s).
_PARENT_POLL_S = 0.5
# How often an idle worker's thread looks whether its process still lives (s).
_IDLE_POLL_S = 0.25
# Longest a new worker may take to start (imports, warm-up) before it is given up and replaced.
_START_TIMEOUT_S = 300.0
# Wait between attempts to start a worker that died while starting (s).
_RESPAWN_BACKOFF_S = 1.0


class WorkerDied(RuntimeError):
    """The worker running a request died; the pool replaces it. Retry shortly."""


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


class Control:
    """A request's cancel flag and its latest progress, carried over its worker's own pipe.

    Given among a request's arguments (``pool.run(run_plan_job, job, control,
    control)``), it reaches the worker as a stand-in with the same two faces:
    ``is_set()``, true once the server has called :meth:`set`, and
    ``update(**fields)``, whose fields come back as :attr:`progress`. One control
    may go with several requests at once (a batch's missions): :meth:`set`
    reaches every worker running one. Used like a ``threading.Event`` on the
    server's side.

    Attributes:
        progress: The last fields the worker reported (replaced whole, never mutated).
        reason: Why it was set (``None``: by the client; else e.g. the server's shutdown).
    """

    def __init__(self) -> None:
        self._flag = threading.Event()
        self._lock = threading.Lock()
        self._listeners: dict[int, Callable[[], None]] = {}
        self.progress: dict[str, Any] = {}
        self.reason: str | None = None

    def set(self, reason: str | None = None) -> None:
        """Cancel: every worker running a request with this control is told at once."""
        if not self._flag.is_set():
            self.reason = reason
        self._flag.set()
        with self._lock:
            listeners = list(self._listeners.values())
        for notify in listeners:
            notify()

    def is_set(self) -> bool:
        """Whether it was cancelled."""
        return self._flag.is_set()

    def _attach(self, key: int, notify: Callable[[], None]) -> bool:
        """Call ``notify`` on :meth:`set` from now on; ``True`` if it is set already."""
        with self._lock:
            self._listeners[key] = notify
        return self._flag.is_set()

    def _detach(self, key: int) -> None:
        with self._lock:
            self._listeners.pop(key, None)


@dataclass(frozen=True, slots=True)
class _Slot:
    """Stands for a :class:`Control` among the arguments sent to a worker."""


class _Live:
    """In a worker: what a request's controls become (cancelled by the server, progress sent back)."""

    def __init__(self, send: Callable[[tuple[str, Any]], None]):
        self.cancelled = threading.Event()
        self._send = send

    def is_set(self) -> bool:
        return self.cancelled.is_set()

    def update(self, **fields: Any) -> None:
        self._send(("progress", fields))


def _init(limits: MapLimits, memory_mb: int | None, parent: int, restart_processes: int = 1) -> None:
    from trailerplan.fleet.jobs import init_worker
    from trailerplan.planner.plan import warm_up

    # Ctrl-C in a terminal reaches the whole process group, and systemd's stop sends SIGTERM
    # to the whole control group: the server stops its workers itself, once the plans they
    # run have had their grace period.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    guard_worker(memory_mb, parent)
    init_worker(limits, restart_processes)
    # Build the compiled kernels now, so that no request pays for them (about 9 s after
    # an install, then a fraction of a second from numba's cache). A worker whose
    # warm-up fails still serves: the kernels are built on first use instead.
    try:
        log.info("worker %d warmed up in %.2f s", os.getpid(), warm_up())
    except Exception:  # pragma: no cover - the warm-up plan is a fixed, tiny one
        log.exception("worker %d: warm-up failed", os.getpid())


def _read(conn: Connection, inbox: queue.SimpleQueue[Any], lives: dict[int, _Live], send: Any) -> None:
    """A worker's reader thread: requests go to ``inbox``; a ``cancel`` reaches its request at once."""
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            inbox.put(None)  # the server closed our pipe
            return
        except Exception as exc:  # arguments that do not unpickle here
            inbox.put(("bad", exc))
            continue
        if msg[0] == "cancel":
            live = lives.get(msg[1])
            if live is not None:  # else that request has ended already
                live.cancelled.set()
            continue
        _, seq, fn, args = msg
        live = lives[seq] = _Live(send)
        inbox.put(("run", seq, fn, tuple(live if isinstance(a, _Slot) else a for a in args)))


def _serve(
    conn: Connection, limits: MapLimits, memory_mb: int | None, parent: int, restart_processes: int = 1
) -> None:
    """A worker process: say ``ready``, then run each request it is sent, one at a time.

    A reader thread takes everything the server sends, so that a ``cancel``
    reaches the running request while this thread plans; sends (the result
    here, progress from the planner) share one lock.
    """
    _init(limits, memory_mb, parent, restart_processes)
    sending = threading.Lock()

    def send(msg: tuple[str, Any]) -> None:
        with sending:
            conn.send(msg)

    inbox: queue.SimpleQueue[Any] = queue.SimpleQueue()
    lives: dict[int, _Live] = {}
    threading.Thread(target=_read, args=(conn, inbox, lives, send), daemon=True).start()
    send(("ready", os.getpid()))
    while True:
        item = inbox.get()
        if item is None:
            os._exit(0)
        if item[0] == "bad":
            send(("started", None))
            send(("error", RuntimeError(f"the worker could not read the request: {type(item[1]).__name__}")))
            continue
        _, seq, fn, args = item
        send(("started", None))
        reply: tuple[str, Any]
        try:
            reply = ("ok", fn(*args))
        except MemoryError:
            reply = ("memory", None)
        except Exception as exc:
            reply = ("error", exc)
        finally:
            lives.pop(seq, None)
        try:
            send(reply)
        except MemoryError:
            send(("memory", None))
        except Exception as exc:  # a result or an exception that does not pickle
            send(("error", RuntimeError(f"the worker could not send its answer: {type(exc).__name__}")))


@dataclass(eq=False)
class _Request:
    """One call waiting for a worker, and the future its caller awaits."""

    fn: Callable[..., Any]
    args: tuple[Any, ...]
    loop: asyncio.AbstractEventLoop
    future: asyncio.Future[Any]
    background: bool
    abandoned: bool = False  # the caller stopped waiting: skip it if not started
    requeued: bool = False

    def settle(self, kind: str, value: Any) -> None:
        """Hand the outcome to the caller's event loop (from a worker's thread)."""

        def done() -> None:
            if self.future.done():
                return
            if kind == "ok":
                self.future.set_result(value)
            else:
                self.future.set_exception(value)

        with contextlib.suppress(RuntimeError):  # a closed loop: nobody waits any more
            self.loop.call_soon_threadsafe(done)


class _Queue:
    """Requests by class (``background`` after the others), first come first served in each."""

    def __init__(self) -> None:
        self._q: queue.PriorityQueue[tuple[int, int, _Request | None]] = queue.PriorityQueue()
        self._order = itertools.count()

    def put(self, req: _Request | None, *, front: bool = False) -> None:
        rank = -1 if req is None else int(req.background)  # a stop goes before anything else
        # A request handed back by a dead worker goes first in its class: it was next already.
        order = -next(self._order) if front else next(self._order)
        self._q.put((rank, order, req))

    def get(self, timeout: float) -> _Request | None:
        """The next request; raises ``queue.Empty`` after ``timeout`` seconds."""
        return self._q.get(timeout=timeout)[2]


@dataclass(eq=False)
class _Worker:
    """One worker process, its pipe, and the server thread that drives it."""

    pool: PlanningPool
    index: int
    proc: Any = None
    conn: Connection | None = None
    pid: int | None = None
    ready: bool = False
    started_once: bool = False
    replacing: bool = False
    thread: threading.Thread = field(init=False)
    # Sends on the pipe: the request from this worker's thread, a cancel from the event loop's.
    sending: threading.Lock = field(default_factory=threading.Lock)

    def __post_init__(self) -> None:
        self.thread = threading.Thread(target=self._drive, name=f"planning-worker-{self.index}", daemon=True)

    def _start(self) -> bool:
        """Start the process and wait for its ``ready``; ``False`` if it died or hung meanwhile."""
        pool = self.pool
        ours, theirs = pool.ctx.Pipe(duplex=True)
        proc = pool.ctx.Process(
            target=_serve,
            args=(theirs, pool.limits, pool.memory_mb, os.getpid(), pool.restart_processes),
            name=f"trailerplan-worker-{self.index}",
            daemon=True,
        )
        proc.start()
        theirs.close()  # ours alone now: its end closes when the process dies, and recv sees EOF
        self.proc, self.conn, self.pid = proc, ours, proc.pid
        try:
            if ours.poll(_START_TIMEOUT_S):
                kind, _ = ours.recv()
                if kind == "ready":
                    self.ready = True
                    return True
        except (EOFError, OSError):
            pass
        self._reap()
        return False

    def _reap(self) -> None:
        self.ready = False
        if self.proc is not None:
            if self.proc.is_alive():
                self.proc.kill()
            self.proc.join(timeout=5)
        if self.conn is not None:
            with self.sending:  # not while a cancel is being sent
                self.conn.close()
        self.proc = self.conn = self.pid = None

    def _drive(self) -> None:
        pool = self.pool
        while not pool.closing.is_set():
            if not self._start():
                if not pool.closing.is_set():
                    log.error("planning worker %d died while starting; starting another", self.index)
                    self._count_restart()
                    time.sleep(_RESPAWN_BACKOFF_S)
                continue
            self.started_once = True
            if self.replacing:
                log.warning("planning worker %d replaced (pid %s)", self.index, self.pid)
                self.replacing = False
            if not self._serve_requests():
                break  # the pool is closing
            # The worker died: replace it (the request it ran has been answered already).
            self._count_restart()
            self._reap()
        self._reap()

    def _count_restart(self) -> None:
        self.replacing = True
        with self.pool.counting:
            self.pool.restarts += 1

    def _serve_requests(self) -> bool:
        """Run requests until the worker dies (``True``) or the pool closes (``False``)."""
        pool = self.pool
        assert self.conn is not None and self.proc is not None
        while True:
            try:
                req = pool.queue.get(_IDLE_POLL_S)
            except queue.Empty:
                if not self.proc.is_alive() and not pool.closing.is_set():
                    log.error("planning worker %d (pid %s) died while idle", self.index, self.pid)
                    return True
                continue
            if req is None:
                return False
            if req.abandoned:
                continue
            started = False
            seq = next(pool.sequence)
            controls = list({id(a): a for a in req.args if isinstance(a, Control)}.values())
            args = tuple(_Slot() if isinstance(a, Control) else a for a in req.args)
            try:
                with self.sending:
                    self.conn.send(("run", seq, req.fn, args))
                # After the request, so that the worker knows it when a cancel comes.
                for c in controls:
                    if c._attach(seq, functools.partial(self._cancel, seq)):
                        self._cancel(seq)
                kind, value = self.conn.recv()
                if kind == "started":
                    started = True
                    kind, value = self.conn.recv()
                    while kind == "progress":
                        for c in controls:
                            c.progress = value
                        kind, value = self.conn.recv()
            except (EOFError, OSError):
                if pool.closing.is_set():  # stopped by shutdown, not dead
                    req.settle("error", WorkerDied("the server is shutting down"))
                    return False
                self._died(req, started)
                return True
            except Exception as exc:  # arguments that do not pickle, an answer that does not unpickle
                req.settle("error", exc)
                continue
            finally:
                for c in controls:
                    c._detach(seq)
            if kind == "ok":
                req.settle("ok", value)
            elif kind == "memory":
                req.settle("error", MemoryError())
            else:
                req.settle("error", value)

    def _cancel(self, seq: int) -> None:
        """Tell the worker to cancel request ``seq`` (from any thread; a gone worker is not told)."""
        conn = self.conn
        if conn is None:
            return
        with self.sending, contextlib.suppress(OSError, ValueError):
            conn.send(("cancel", seq))

    def _died(self, req: _Request, started: bool) -> None:
        if started or req.requeued:
            log.error(
                "planning worker %d (pid %s) died running a request; replacing it", self.index, self.pid
            )
            req.settle("error", WorkerDied("the planning worker died while running this request; retry"))
        else:
            # It died before it took the request: another worker runs it, once.
            log.error(
                "planning worker %d (pid %s) died; its next request goes to another", self.index, self.pid
            )
            req.requeued = True
            self.pool.queue.put(req, front=True)


class PlanningPool:
    """Worker processes, each replaced on its own when it dies.

    Args:
        workers: Worker processes.
        limits: Map limits each worker applies.
        memory_mb: Address-space cap per worker (MiB), or ``None`` for none.
    """

    def __init__(self, workers: int, limits: MapLimits, memory_mb: int | None, *, restart_processes: int = 1):
        self.workers = workers
        self.limits = limits
        self.memory_mb = memory_mb
        self.restart_processes = restart_processes
        self.ctx = multiprocessing.get_context("spawn")
        self.restarts = 0
        self.counting = threading.Lock()
        self.queue = _Queue()
        self.closing = threading.Event()
        self.sequence = itertools.count()  # request numbers, for cancels over the pipes
        self._workers = [_Worker(self, i) for i in range(workers)]
        for w in self._workers:  # start the workers now, not on the first requests
            w.thread.start()

    @property
    def state(self) -> str:
        """``ok``; ``starting`` till each worker has warmed up; ``rebuilding`` while one is replaced."""
        if any(w.replacing for w in self._workers):
            return "rebuilding"
        return "ok" if all(w.started_once for w in self._workers) else "starting"

    def pids(self) -> list[int]:
        """Process ids of the live workers, ready or still starting (for operators and crash tests)."""
        return sorted(w.pid for w in self._workers if w.pid is not None)

    async def run(self, fn: Callable[..., Any], *args: Any, background: bool = False) -> Any:
        """Run ``fn(*args)`` in a worker and await its result.

        Args:
            fn: A module-level function (it is pickled by name).
            *args: Its arguments (pickled; a :class:`Control` reaches the worker as its stand-in).
            background: Queue behind every other request (batch missions).

        Raises:
            WorkerDied: the worker running it died (it is replaced; the request is not run again).
            InvalidRequestError: the request needed more memory than the worker's cap.
        """
        loop = asyncio.get_running_loop()
        req = _Request(fn, args, loop, loop.create_future(), background)
        self.queue.put(req)
        try:
            return await req.future
        except MemoryError:
            # The worker's address-space cap stopped this request; the worker itself lives on.
            raise InvalidRequestError(
                f"needs more memory than a worker may use ({self.memory_mb} MiB: "
                "TRAILERPLAN_WORKER_MEMORY_MB)",
                field="body",
            ) from None
        except asyncio.CancelledError:
            req.abandoned = True  # not started yet: no worker takes it; started: its answer is dropped
            raise

    def shutdown(self) -> None:
        """Stop every worker."""
        self.closing.set()
        for _ in self._workers:
            self.queue.put(None)
        for w in self._workers:
            if w.proc is not None and w.proc.is_alive():
                w.proc.kill()
        for w in self._workers:
            w.thread.join(timeout=5)


class ClusterPool:
    """The pool's interface over a Dask distributed scheduler (``TRAILERPLAN_CLUSTER``).

    The same worker functions run on the cluster's workers, so the same seeds
    give the same plans. What does not cross the network: the request's
    :class:`Control` (its cancel flag and progress box), so a job on a cluster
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

    async def run(self, fn: Callable[..., Any], *args: Any, background: bool = False) -> Any:
        """Run ``fn(*args)`` on a cluster worker and await its result (``background``: the cluster orders).

        Raises:
            WorkerDied: the cluster lost the task's worker.
        """
        local = tuple(None if isinstance(a, Control) else a for a in args)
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
