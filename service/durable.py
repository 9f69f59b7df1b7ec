"""Durable work: jobs, batches and audits are rows in the store, kept current by the replica running them.

A route records its work with the request it was made from
(:meth:`~trailerplan.service.storage.Store.add_work`) before it answers 202,
and :func:`finish` writes how it ended. What runs in this process is also
registered here as :class:`LocalWork` (its cancel, its live progress); the
:class:`Supervisor`, one task per server, then:

- every ``POLL_S`` asks the store whether work running here was cancelled
  through another replica (``DELETE`` there sets ``cancel_requested``), and
  cancels it here;
- writes the live progress of what runs here, when it changed, at most every
  ``PROGRESS_S`` (a plan's progress changes ten times a second: every change
  would be a write, and an fsync on SQLite);
- says this replica is alive (its rows' and pending keys' heartbeat) every
  third of ``work_lease_s``, and interrupts the work of any replica whose
  heartbeat is older than the lease: that replica died.

What the routes show is the row, or the live object when the work runs here
(fresher than the row by up to ``PROGRESS_S``).
"""

from __future__ import annotations

import asyncio
import functools
import logging
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from fastapi.concurrency import run_in_threadpool

from trailerplan.service.storage import NotFound, is_disk_full

if TYPE_CHECKING:
    from trailerplan.service.deps import Runtime

__all__ = ["STALE_REASON", "LocalWork", "Supervisor", "finish"]

log = logging.getLogger("trailerplan.service")

# How often the store is asked whether work running here was cancelled elsewhere (s).
POLL_S = 0.25
# Shortest time between two progress writes of one piece of work (s).
PROGRESS_S = 0.5
# Why the work of a replica that stopped heartbeating is interrupted.
STALE_REASON = "the replica running this stopped (no heartbeat within the lease)"


@dataclass(eq=False)
class LocalWork:
    """A piece of work running in this process: how to cancel it and what its progress is now.

    Attributes:
        cancel: Cancels it (a cancel asked for through another replica).
        progress: Its live progress, as the row keeps it.
        running: Whether it has started (the row says ``running`` from then on).
    """

    kind: str
    cancel: Callable[[], None]
    progress: Callable[[], dict[str, Any]]
    running: Callable[[], bool] = lambda: True
    written: dict[str, Any] = field(default_factory=dict)
    written_at: float = 0.0
    started: bool = False


class Supervisor:
    """The one loop that keeps this replica's rows current and finds dead replicas' work.

    Args:
        rt: The runtime (its store, settings and the work running here).
        requeue: Called with the kinds of work to take up again after interrupting a
            dead replica's (``requeue_interrupted``); ``None``: leave them interrupted.
    """

    def __init__(self, rt: Runtime, requeue: Callable[[], Awaitable[None]] | None = None):
        self.rt = rt
        self.local: dict[str, LocalWork] = {}
        self.requeue = requeue
        # Held around every write of a row followed here: a progress write never lands after
        # the final one (finish() takes it too).
        self.lock = asyncio.Lock()
        self._task: asyncio.Task | None = None

    def add(self, ident: str, work: LocalWork) -> None:
        """Follow a piece of work running here."""
        self.local[ident] = work

    def start(self) -> None:
        """Begin the loop (on the event loop)."""
        self._task = asyncio.ensure_future(self._loop())

    async def stop(self) -> None:
        """End the loop; the rows keep their last state."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)

    async def _loop(self) -> None:
        lease = self.rt.settings.work_lease_s
        beat_every = lease / 3
        next_beat = 0.0
        while True:
            try:
                await self._poll()
                now = time.monotonic()
                if now >= next_beat:
                    next_beat = now + beat_every
                    await self._beat(lease)
            except asyncio.CancelledError:
                raise
            except Exception as exc:  # a database hiccup: said, and tried again next time
                if is_disk_full(exc):
                    # Said once per round, without a traceback: /health shows the disk too.
                    log.warning("the disk is full: the progress of running work is not written")
                else:
                    log.exception("the work supervisor's round failed")
            await asyncio.sleep(POLL_S)

    async def _poll(self) -> None:
        store = self.rt.store
        now = time.monotonic()
        for ident in list(self.local):
            async with self.lock:
                work = self.local.get(ident)
                if work is None:
                    continue  # ended meanwhile: its row has its end
                try:
                    if await run_in_threadpool(store.cancel_requested, ident):
                        work.cancel()
                    progress = work.progress()
                    started = work.running()
                    if (started and not work.started) or (
                        progress != work.written and now - work.written_at >= PROGRESS_S
                    ):
                        status = "running" if started else None
                        await run_in_threadpool(
                            functools.partial(store.update_work, ident, status=status, progress=progress)
                        )
                        work.written, work.written_at, work.started = progress, now, started
                except NotFound:
                    self.local.pop(ident, None)  # deleted meanwhile: nothing to follow

    async def _beat(self, lease: float) -> None:
        store, me = self.rt.store, self.rt.settings.replica_id
        await run_in_threadpool(store.heartbeat, me)
        stale = time.time() - lease
        dead = await run_in_threadpool(
            lambda: store.interrupt(owner=None, stale_before=stale, reason=STALE_REASON)
        )
        await run_in_threadpool(lambda: store.release_pending_keys(owner=None, stale_before=stale))
        if dead:
            log.warning("interrupted %d pieces of work of replicas that stopped heartbeating", len(dead))
            if self.requeue is not None and not self.rt.draining:  # not onto a server that stops
                await self.requeue()


async def finish(
    rt: Runtime,
    ident: str,
    status: str,
    result: dict[str, Any] | None = None,
    reason: str | None = None,
    progress: dict[str, Any] | None = None,
) -> None:
    """Write how a piece of work ended, and stop following it.

    A failure to write (a full disk, the database gone at shutdown) is logged: the
    restart then finds the row queued or running and marks it interrupted.
    """
    # The store's final statuses say ``error`` for what batches and audits call ``failed``
    # (tasks.batch_row_view and audit_row_view read it back).
    status = "error" if status == "failed" else status
    async with rt.supervisor.lock:
        rt.supervisor.local.pop(ident, None)
        try:
            end = functools.partial(
                rt.store.update_work, ident, status=status, result=result, reason=reason, progress=progress
            )
            await run_in_threadpool(end, finished=time.time())
        except Exception as exc:
            if is_disk_full(exc):
                log.warning("the disk is full: the end of work %s (%s) is not written", ident, status)
            else:
                log.exception("could not record the end of work %s (%s)", ident, status)
