"""What a worker process runs to plan: the one function the HTTP pool, the batch runner and Dask share.

A :class:`PlanJob` (domain values, validated once at the edge) goes to a
worker; a :class:`JobOutcome` comes back. Both are frozen and pickle, so the
local pool, the server's pool and a Dask cluster carry them alike. Maps travel
as typed references (:mod:`trailerplan.maps.refs`), so that a job stays small
and a worker's caches can key on it. Input errors come back as data
(:class:`~trailerplan.errors.ErrorInfo`), so the server maps them without
unpickling exception types.

>>> from trailerplan.kinematics.train import train_from_mapping
>>> from trailerplan.maps.refs import BundledMap
>>> from trailerplan.planner.problem import Goal, PlanOptions, Start
>>> train = train_from_mapping({"tractor": {"kind": "car", "min_turning_radius": 1.2,
...                                         "front": 0.6, "rear": 0.2, "width": 0.6}})
>>> job = PlanJob(BundledMap("demo-warehouse"), train, Start(6, 4, 0), Goal(12, 4, 0),
...               PlanOptions(seed=3, time_limit=5))
>>> outcome = run_plan_job(job)
>>> outcome.status, outcome.document["metrics"]["length_m"] > 5.9
('solved', True)
>>> run_plan_job(PlanJob(BundledMap("demo-warehouse"), train, Start(0.1, 0.1, 0), Goal(12, 4, 0),
...                      PlanOptions())).error.type
'StartInCollision'
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from typing import Any, Literal, TypeVar

from trailerplan.errors import ErrorInfo, InvalidInputError, error_info
from trailerplan.kinematics.train import Train, train_to_mapping
from trailerplan.maps.model import MapLimits
from trailerplan.maps.refs import MapRef, load_map_ref, ref_to_dict
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.plan import PlanCaches, Progress, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

__all__ = [
    "JobOutcome",
    "PlanDocument",
    "PlanJob",
    "WorkerState",
    "dask_map",
    "init_worker",
    "local_map",
    "run_plan_job",
    "worker_state",
]

K = TypeVar("K")
A = TypeVar("A")
R = TypeVar("R")

# A plan's JSON document (docs: ``trailerplan plan --out``): what is stored and served.
PlanDocument = dict[str, Any]


@dataclass(frozen=True, slots=True)
class PlanJob:
    """One planning request, validated: the map by reference and the domain values."""

    map: MapRef
    train: Train
    start: Start
    goal: Goal
    options: PlanOptions

    def input_hash(self, map_hash: str) -> str:
        """SHA-256 of the job's inputs, the map's content hash standing in for its reference.

        A batch keeps a mission's plan while this is unchanged.
        """
        canonical = {
            "map": map_hash,
            "train": train_to_mapping(self.train),
            "start": asdict(self.start),
            "goal": asdict(self.goal),
            "options": asdict(self.options),
        }
        text = json.dumps(canonical, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True, slots=True)
class JobOutcome:
    """How a job ended.

    Attributes:
        status: ``solved`` or ``no_path`` (both with ``document``), ``invalid`` (an input
            error, with ``error``), ``cancelled`` (before or during the search; nothing
            to store), or ``failed`` (the worker died; with ``error``).
        document: The plan document, for ``solved`` and ``no_path``.
        error: What was wrong, for ``invalid`` and ``failed``.
    """

    status: Literal["solved", "no_path", "invalid", "cancelled", "failed"]
    document: PlanDocument | None = None
    error: ErrorInfo | None = None

    @classmethod
    def planned(cls, document: PlanDocument) -> JobOutcome:
        """A plan, solved or not."""
        return cls(document["status"], document=document)

    @classmethod
    def invalid(cls, exc: InvalidInputError) -> JobOutcome:
        """An input error."""
        return cls("invalid", error=error_info(exc))

    @classmethod
    def worker_died(cls, message: str) -> JobOutcome:
        """The worker running the job died."""
        return cls("failed", error=ErrorInfo("WorkerDied", message, None, message, None))

    @property
    def has_plan(self) -> bool:
        """Whether there is a plan document (``solved`` or ``no_path``)."""
        return self.document is not None

    @property
    def solved(self) -> bool:
        """Whether the job found a path."""
        return self.status == "solved"


class WorkerState:
    """Per-process state of a planning worker: its limits and its plan caches.

    One instance lives in each worker process (set by :func:`init_worker`); the
    server process itself holds none. ``worlds`` holds the route audit's loaded
    maps and collision worlds (:mod:`trailerplan.fleet.audit`), which a worker
    checks hundreds of moves against.
    """

    current: WorkerState | None = None

    def __init__(self, limits: MapLimits, restart_processes: int = 1):
        self.limits = limits
        # Processes a long plan's restarts run in (planner.plan's restart_processes).
        self.restart_processes = restart_processes
        # Geometry, heuristic graphs and collision worlds, kept between this worker's plans.
        self.caches = PlanCaches()
        # The audit's maps and collision worlds by map hash, train and margin (fleet/audit.py).
        self.worlds: OrderedDict[Any, Any] = OrderedDict()


def init_worker(limits: MapLimits, restart_processes: int = 1) -> None:
    """Process-pool initializer: build this worker's state."""
    WorkerState.current = WorkerState(limits, restart_processes)


def worker_state() -> WorkerState:
    """The worker state of this process (default limits in a worker that ran no initializer)."""
    if WorkerState.current is None:  # a Dask worker, which ran no initializer
        init_worker(MapLimits())
    assert WorkerState.current is not None
    return WorkerState.current


def run_plan_job(job: PlanJob, cancel: Any = None, progress: Any = None) -> JobOutcome:
    """Plan one job in a worker process.

    Args:
        job: The validated request.
        cancel: An event-like object (``is_set()``) that cancels the search.
        progress: A mapping (a manager's dict) the worker keeps up to date:
            ``stage``, ``elapsed_s``, ``motions_tried``, ``best_length_m``.

    Returns:
        The plan (``solved`` or ``no_path``, with its document), ``invalid`` with the
        input error, or ``cancelled`` if cancelled before it began.
    """
    state = worker_state()
    report = _reporter(progress)
    report(Progress("loading", 0.0, 0))
    if cancel is not None and cancel.is_set():
        return JobOutcome("cancelled")  # while it waited for a worker: nothing to plan
    try:
        grid_map = load_map_ref(job.map, state.limits)
        last = {"t": 0.0, "stop": False}

        def should_stop() -> bool:
            # The event lives in a manager process: ask it at most every 50 ms.
            now = time.monotonic()
            if cancel is not None and now - last["t"] > 0.05:
                last["t"] = now
                last["stop"] = bool(cancel.is_set())
            return bool(last["stop"])

        result = plan(
            grid_map,
            job.train,
            job.start,
            job.goal,
            job.options,
            should_stop=should_stop,
            progress=report,
            caches=state.caches,
            restart_processes=state.restart_processes,
        )
        doc = plan_to_dict(result)
        doc["inputs"]["map"]["ref"] = ref_to_dict(job.map)
        return JobOutcome.planned(doc)
    except InvalidInputError as exc:
        return JobOutcome.invalid(exc)


def _reporter(box: Any) -> Callable[[Progress], None]:
    """A progress callback writing to ``box`` (a manager's dict) at most every 0.1 s, or on a new stage."""
    last: dict[str, Any] = {"t": -1.0, "stage": ""}

    def report(p: Progress) -> None:
        if box is None:
            return
        now = time.monotonic()
        if p.stage == last["stage"] and now - last["t"] < 0.1:
            return
        last["t"], last["stage"] = now, p.stage
        box.update(
            stage=p.stage,
            elapsed_s=round(p.elapsed_s, 3),
            motions_tried=p.motions_tried,
            best_length_m=p.best_length_m,
            lower_bound_m=p.lower_bound_m,
        )

    return report


def local_map(fn: Callable[[A], R], items: Sequence[tuple[K, A]], workers: int) -> Iterator[tuple[K, R]]:
    """``(key, fn(arg))`` for every ``(key, arg)``, on ``workers`` local worker processes, as each ends.

    The one local pool of the batch runner, the audit and the matrix: each worker is
    initialised as a planning worker (:func:`init_worker`); what is left when the
    caller stops reading is cancelled.
    """
    with ProcessPoolExecutor(workers, initializer=init_worker, initargs=(MapLimits(),)) as pool:
        pending = {pool.submit(fn, arg): key for key, arg in items}
        try:
            while pending:
                done, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in done:
                    yield pending.pop(fut), fut.result()
        finally:
            for fut in pending:
                fut.cancel()


def dask_map(
    fn: Callable[[A], R], items: Sequence[tuple[K, A]], address: str, prefix: str
) -> Iterator[tuple[K, R]]:
    """As :func:`local_map`, on the Dask cluster whose scheduler is at ``address``."""
    from distributed import Client, as_completed

    with Client(address, timeout="20s") as client:
        futures = {
            client.submit(fn, arg, key=f"{prefix}-{i}-{os.getpid()}", pure=False): key
            for i, (key, arg) in enumerate(items)
        }
        for fut in as_completed(list(futures)):
            yield futures[fut], fut.result()
