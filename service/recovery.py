"""What a server does with work it finds in the store as it starts: nothing runs forever, nothing is lost.

Work this replica owned that is still ``queued`` or ``running`` was running
when it stopped (killed, or past its grace period): it becomes
``interrupted``, with the time and the reason. So does any replica's work
whose heartbeat is older than ``work_lease_s``: that replica died. Pending
Idempotency-Keys of this replica (or stale ones) are released, so a retry with
the same key does the work instead of a 409 for the key's whole TTL.

With ``requeue_interrupted``, interrupted work is taken up here
(:meth:`~trailerplan.service.storage.Store.take_interrupted`: each row by one
replica): a job plans again from its request, a batch resumes from its folder
(its finished missions are kept), an audit starts over.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Awaitable, Callable

from fastapi.concurrency import run_in_threadpool

from trailerplan.service.deps import SHUTDOWN_REASON, Runtime
from trailerplan.service.durable import STALE_REASON
from trailerplan.service.routes import audits, batches, jobs
from trailerplan.service.storage import WorkRow

__all__ = ["recover", "requeue"]

log = logging.getLogger("trailerplan.service")

# How often work taken up again looks for free places in the queue (s).
_PLACE_POLL_S = 0.5

Resume = Callable[[Runtime, WorkRow], Awaitable[bool]]

_RESUMERS: dict[str, Resume] = {
    "job": jobs.resume,
    "batch": batches.resume,
    "audit": audits.resume,
}


async def recover(rt: Runtime) -> None:
    """At start-up, before the first request: interrupt what was cut off, release its keys, requeue."""
    store, me, lease = rt.store, rt.settings.replica_id, rt.settings.work_lease_s
    stale = time.time() - lease
    own = await run_in_threadpool(
        lambda: store.interrupt(owner=me, stale_before=None, reason=SHUTDOWN_REASON)
    )
    dead = await run_in_threadpool(
        lambda: store.interrupt(owner=None, stale_before=stale, reason=STALE_REASON)
    )
    keys = await run_in_threadpool(lambda: store.release_pending_keys(owner=me, stale_before=stale))
    if own or dead or keys:
        log.warning(
            "start-up: %d pieces of work of this replica and %d of dead replicas interrupted, "
            "%d pending Idempotency-Keys released",
            len(own),
            len(dead),
            keys,
        )
    if rt.settings.requeue_interrupted:
        await requeue(rt)


async def requeue(rt: Runtime) -> None:
    """Take every interrupted job, batch and audit up here, each as soon as the queue has places for it."""
    for kind, resume in _RESUMERS.items():
        rows = await run_in_threadpool(rt.store.take_interrupted, kind, rt.settings.replica_id)
        if rows:
            log.info("taking up %d interrupted %ss again", len(rows), kind)
        for row in rows:
            task = asyncio.ensure_future(_when_free(rt, resume, row))
            rt.resuming.add(task)
            task.add_done_callback(rt.resuming.discard)


async def _when_free(
    rt: Runtime, resume: Callable[[Runtime, WorkRow], Awaitable[bool]], row: WorkRow
) -> None:
    # Queued meanwhile, owned and heartbeated here: a stop before it starts interrupts it again.
    try:
        while not rt.draining:
            if await resume(rt, row):
                return
            await asyncio.sleep(_PLACE_POLL_S)
    except Exception:
        log.exception("could not take up %s %s again", row.kind, row.id)
