"""Shared dependencies of the routes: the runtime (store, pool, settings) and the API key.

The :class:`Runtime` is built by the app's lifespan, never at import time,
and reached by every route through :data:`RuntimeDep`.
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
import logging
import time
import weakref
from collections.abc import Awaitable, Callable, Mapping
from typing import Annotated, Any

from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool

from trailerplan.errors import InvalidRequestError, InvalidTrainError, check_label
from trailerplan.fleet.jobs import PlanJob
from trailerplan.fleet.matrix import MatrixCache
from trailerplan.kinematics.train import Train
from trailerplan.maps import refs as maprefs
from trailerplan.maps.bundled import BUNDLED, load_map
from trailerplan.maps.model import MapLimits
from trailerplan.maps.summary import map_summary
from trailerplan.service.dispatch import Dispatcher
from trailerplan.service.durable import Supervisor
from trailerplan.service.errors import Conflict, QueueFull, ShuttingDown, Unauthorized
from trailerplan.service.pool import ClusterPool, Control, PlanningPool
from trailerplan.service.schemas import MapRef, PlanRequest, to_job
from trailerplan.service.settings import Settings
from trailerplan.service.storage import NotFound, StorageFull, Store, WorkRow
from trailerplan.service.tasks import TaskRegistry

__all__ = [
    "SHUTDOWN_REASON",
    "Answered",
    "Runtime",
    "RuntimeDep",
    "Slots",
    "Ticket",
    "get_runtime",
    "idempotent",
    "require_api_key",
]

# Longest Idempotency-Key accepted.
MAX_KEY = 200

# Why work the server's shutdown cut short ends ``interrupted`` (a job's, a batch's reason).
SHUTDOWN_REASON = "the server stopped while this ran"
# After the grace period's cut, how long background work has to record how it ended (s):
# a worker lets go of a cancelled plan within about 50 ms.
_SETTLE_S = 5.0

log = logging.getLogger("trailerplan.service")


class Answered(Exception):
    """Ends a request's work with an answer of its own (an input error, a hang-up), not its result.

    Raised inside :func:`idempotent`'s ``produce``, it releases the key (nothing
    was done that a retry should get back); the route returns ``response``.
    """

    def __init__(self, response: Any):
        self.response = response
        super().__init__("answered")


class Ticket:
    """Places held in the planning queue; :meth:`release` gives them back (once)."""

    def __init__(self, slots: Slots, count: int):
        self._slots = slots
        self.count = count

    def release(self) -> None:
        """Give the places back (a second call does nothing)."""
        self._slots.used -= self.count
        self.count = 0


class Slots:
    """The one bounded planning queue: every plan, job and batch mission waiting or running holds a place.

    Taking places never waits: when they are not free the request is refused at
    once (:class:`QueueFull`, a 503 with ``Retry-After``). Used only on the event
    loop's thread, so taking is atomic: nothing awaits between the check and the count.
    """

    def __init__(self, size: int):
        self.size = size
        self.used = 0

    def take(self, count: int = 1) -> Ticket:
        """Hold ``count`` places.

        Raises:
            QueueFull: fewer than ``count`` places are free.
        """
        if self.used + count > self.size:
            raise QueueFull(
                f"{self.used} plans and batch missions are queued or running "
                f"(limit {self.size}); this needs {count}"
            )
        self.used += count
        return Ticket(self, count)


class Runtime:
    """What the app builds at start-up and tears down at shutdown."""

    def __init__(self, settings: Settings):
        self.settings = settings
        self.admission = settings.admission()
        self.limits = MapLimits(
            max_cells=settings.max_map_cells,
            max_features=settings.max_map_features,
            max_vertices=settings.max_map_vertices,
        )
        self.store = Store(
            settings.database(), min_free_bytes=settings.min_free_mb * 1024 * 1024, data_dir=settings.data_dir
        )
        self.pool: PlanningPool | ClusterPool = (
            ClusterPool(settings.cluster)
            if settings.cluster
            else PlanningPool(
                settings.workers,
                self.limits,
                settings.worker_memory_mb,
                restart_processes=settings.restart_processes,
            )
        )
        # Every cancel flag handed out (plans held open, jobs, batches): the shutdown's cut sets them.
        self.controls: weakref.WeakSet[Control] = weakref.WeakSet()
        # Set by the lifespan: where a signal handler hands the drain to.
        self.loop: asyncio.AbstractEventLoop | None = None
        # When draining (after SIGTERM): the monotonic time the grace period ends.
        self.drain_deadline: float | None = None
        self._cut: asyncio.TimerHandle | None = None
        self.slots = Slots(settings.queue_size)
        self.tasks = TaskRegistry(settings.max_jobs)
        # Keeps this replica's work rows current (service/durable.py); started by the lifespan.
        self.supervisor = Supervisor(self)
        # Interrupted work taken up again, waiting for places in the queue (service/recovery.py).
        self.resuming: set[asyncio.Task] = set()
        self._key = settings.api_key.encode() if settings.api_key is not None else None
        self._bundled: list[dict[str, Any]] | None = None
        # Distance matrices by map hash, train, stations and options (fleet/matrix.py).
        self.matrices = MatrixCache(None, capacity=32)
        # The vehicles' side: one MQTT link for the server, when a broker is configured.
        self.dispatcher = Dispatcher(settings, self.store) if settings.mqtt_url else None

    def vehicles(self) -> Dispatcher:
        """The dispatcher.

        Raises:
            Conflict: no broker is configured.
        """
        if self.dispatcher is None:
            raise Conflict("no MQTT broker is configured: set TRAILERPLAN_MQTT_URL=mqtt://host:port")
        return self.dispatcher

    @property
    def in_flight(self) -> int:
        """Plans, jobs and batch missions waiting or running (what ``/health`` shows)."""
        return self.slots.used

    def require_space(self) -> None:
        """Refuse a write at once while the data dir is low on space, before any work for it.

        Raises:
            StorageFull: under ``min_free_mb`` free (507).
        """
        if self.store.disk_low():
            raise StorageFull(
                f"the server's disk is full (under {self.settings.min_free_mb} MiB free); "
                "delete stored plans or maps, or retry later"
            )

    def bundled_summaries(self) -> list[dict[str, Any]]:
        """Summaries of the bundled maps (loaded once, on first use)."""
        if self._bundled is None:
            self._bundled = [
                {**map_summary(load_map(b.name), labels=True), "id": b.name, "read_only": True}
                for b in BUNDLED
            ]
        return self._bundled

    def key_matches(self, given: str | None) -> bool:
        """Whether a request's X-API-Key is right (always, when the server has no key)."""
        if self._key is None:
            return True
        return hmac.compare_digest((given or "").encode(), self._key)

    async def work_view(
        self, kind: str, ident: str, running: Mapping[str, Any], from_row: Callable[[WorkRow], dict[str, Any]]
    ) -> dict[str, Any]:
        """A job's, batch's or audit's view: as it runs here (in ``running``), else as its row says.

        Both read files or the store, so both run in the thread pool, off the event loop.

        Raises:
            NotFound: no such work of this kind.
        """
        task = running.get(ident)
        if task is not None:
            view: dict[str, Any] = await run_in_threadpool(task.view)
            return view
        row = await run_in_threadpool(self.store.work, ident, kind)
        return await run_in_threadpool(from_row, row)

    def stored_map(self, ident: str) -> maprefs.StoredMap:
        """A stored map's reference, with its files."""
        name, kind, files = self.store.map_files(ident)
        return maprefs.StoredMap(ident, kind, name, files)

    def map_ref(self, ref: MapRef) -> maprefs.MapRef:
        """The typed reference of a request's map.

        Raises:
            NotFound: an unknown bundled name or stored id.
        """
        if ref.name is not None:
            if not any(b.name == ref.name for b in BUNDLED):
                raise NotFound("bundled map", ref.name)
            return maprefs.BundledMap(ref.name)
        if ref.id is not None:
            return self.stored_map(ref.id)
        assert ref.geojson is not None  # MapRef holds exactly one of the three
        return maprefs.InlineLayout(ref.geojson)

    def train(self, raw: dict[str, Any]) -> Train:
        """A request's train, validated (or a stored one, for ``{"id": ...}``).

        Raises:
            InvalidTrainError: naming the field.
            NotFound: an unknown stored id.
        """
        spec = raw
        if set(raw) == {"id"}:
            spec = self.store.train(check_label(raw["id"], "train.id"))
        try:
            return self.admission.train(spec)
        except InvalidTrainError as exc:
            # Named by its path in the request body, as every other field of a request is.
            field = f"train.{exc.field}" if exc.field else "train"
            raise InvalidTrainError(exc.problem, field=field) from None

    def job_for(self, req: PlanRequest) -> tuple[PlanJob, Ticket]:
        """The worker job of a ``POST /plan`` or ``POST /jobs`` body, and its place in the queue.

        Checked in this order: the body (422), the disk (507), the queue (503). The
        caller releases the ticket when the job has ended.

        Raises:
            InvalidInputError: a field out of range (naming it).
            NotFound: an unknown map or train id.
            StorageFull: no room to store the plan.
            QueueFull: every planning place is taken.
        """
        job = to_job(req, self.map_ref(req.map), self.train(req.train), self.admission)
        self.require_space()
        return job, self.slots.take(1)

    async def store_plan(self, doc: dict[str, Any]) -> str:
        """Store a plan document (pruning old ones if a retention is set); returns its id."""
        ident: str = await run_in_threadpool(self.store.add_plan, doc)
        if self.settings.plan_retention is not None:
            await run_in_threadpool(self.store.prune_plans, self.settings.plan_retention)
        return ident

    def control(self) -> Control:
        """A fresh cancel flag and progress box for a request, cut short by the shutdown's grace period."""
        c = Control()
        self.controls.add(c)
        return c

    @property
    def draining(self) -> bool:
        """Whether the server is shutting down (no new connections; the running work has its grace)."""
        return self.drain_deadline is not None

    def request_drain(self) -> None:
        """Begin draining, from a signal handler (the drain itself runs on the event loop)."""
        if self.loop is not None:
            self.loop.call_soon_threadsafe(self.begin_drain)

    def begin_drain(self, grace_s: float | None = None) -> None:
        """Give the running work ``grace_s`` (default: the ``shutdown_grace_s`` setting), then cut it.

        On the event loop; a second call does nothing. Uvicorn has closed the
        listening socket by now, so no new connection comes in.
        """
        if self.drain_deadline is not None:
            return
        grace = self.settings.shutdown_grace_s if grace_s is None else grace_s
        self.drain_deadline = time.monotonic() + grace
        if self.slots.used:
            log.info("shutting down: %d plans and missions have %.3g s to finish", self.slots.used, grace)
        self._cut = asyncio.get_running_loop().call_later(grace, self.cut)

    def cut(self) -> None:
        """The grace period is over: cancel every plan, job, batch and audit still running."""
        running = [c for c in self.controls if not c.is_set()]
        if running:
            log.warning("shutting down: cancelling %d plans still running", len(running))
        for c in running:
            c.set(SHUTDOWN_REASON)
        for audit in self.tasks.audits.values():
            if audit.task is not None and not audit.task.done():
                audit.task.cancel()

    async def aclose(self) -> None:
        """At shutdown: let background work finish within the grace period, then stop everything.

        Without a drain begun by a signal (an in-process client's exit), the work is cut at once.
        """
        self.begin_drain(0.0)  # nothing if a signal began it already
        assert self.drain_deadline is not None
        pending = self.tasks.running()
        if pending:
            left = max(0.0, self.drain_deadline - time.monotonic())
            await asyncio.wait(pending, timeout=left + _SETTLE_S)
        self.tasks.cancel_all()
        pending = self.tasks.running()
        if pending:
            await asyncio.wait(pending, timeout=_SETTLE_S)
        if self._cut is not None:
            self._cut.cancel()
        for waiting in self.resuming:
            waiting.cancel()
        await self.supervisor.stop()
        self.close()

    def close(self) -> None:
        """Stop the background work and the workers, and close the database."""
        self.tasks.cancel_all()
        if self.dispatcher is not None:
            self.dispatcher.close()
        self.pool.shutdown()
        self.store.close()


def get_runtime(request: Request) -> Runtime:
    """The app's runtime (built by its lifespan)."""
    rt: Runtime = request.app.state.runtime
    return rt


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]


async def require_api_key(request: Request, rt: RuntimeDep) -> None:
    """Refuse a request without the right X-API-Key (when the server has a key).

    Raises:
        Unauthorized: missing or wrong key.
    """
    if not rt.key_matches(request.headers.get("x-api-key")):
        raise Unauthorized


async def idempotent(
    request: Request,
    rt: Runtime,
    route: str,
    body: Any,
    produce: Callable[[], Awaitable[tuple[int, dict[str, Any]]]],
) -> tuple[int, dict[str, Any]]:
    """Answer once per ``Idempotency-Key``: a repeat with the same body gets the first answer.

    ``body`` is the request's parsed body (compared canonically, so spacing and
    key order do not matter); ``produce`` does the work and returns ``(status,
    answer)``, where the answer is small (ids), from which the route builds its
    response. Without the header, ``produce`` just runs.

    Raises:
        InvalidRequestError: a malformed key, or the key with a different body (422).
        Conflict: the first request with this key is still being answered (409).
    """
    key = request.headers.get("idempotency-key")
    if key is None:
        return await produce()
    if not 0 < len(key) <= MAX_KEY or not key.isascii() or not key.isprintable():
        raise InvalidRequestError(
            f"must be 1 to {MAX_KEY} printable ASCII characters", field="Idempotency-Key"
        )
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
    digest = hashlib.sha256(canonical.encode()).hexdigest()
    ttl = rt.settings.idempotency_ttl_s
    state, first = await run_in_threadpool(
        rt.store.claim_key, key, route, digest, ttl, rt.settings.replica_id
    )
    if state == "mismatch":
        raise InvalidRequestError("was already used with a different request body", field="Idempotency-Key")
    if state == "pending":
        raise Conflict("a request with this key is still being answered; retry", "Idempotency-Key", 1)
    if state == "done":
        code, answer = first
        return code, answer
    try:
        code, answer = await produce()
    except BaseException:
        await run_in_threadpool(rt.store.release_key, key, route)
        raise
    await run_in_threadpool(rt.store.finish_key, key, route, code, answer)
    return code, answer


async def plan_while_connected(
    rt: Runtime, job: PlanJob, ticket: Ticket, request: Request
) -> tuple[Any, Any]:
    """Plan ``job`` in the pool until it ends or the client hangs up (which cancels it).

    The ticket's queue place is given back however it ends. Returns the
    :class:`~trailerplan.fleet.jobs.JobOutcome` and the cancel flag (set if the
    client went away).

    Raises:
        ShuttingDown: the server's shutdown cut the plan short (it ran past the grace period).
    """
    from trailerplan.fleet.jobs import run_plan_job

    try:
        cancel = rt.control()
        task = asyncio.ensure_future(rt.pool.run(run_plan_job, job, cancel))
        while True:
            done, _ = await asyncio.wait({task}, timeout=0.1)
            if done:
                break
            if await request.is_disconnected():
                cancel.set()  # frees the worker within ~50 ms
        if cancel.reason == SHUTDOWN_REASON:
            raise ShuttingDown(
                f"the server is shutting down and this plan ran past its grace period "
                f"({rt.settings.shutdown_grace_s:g} s); retry"
            )
        return task.result(), cancel
    finally:
        ticket.release()
