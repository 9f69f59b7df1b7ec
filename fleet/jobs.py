"""What a worker process runs to plan: the one function the HTTP pool, the batch runner and Dask share.

The HTTP service's pool, the batch runner's local pool and a Dask cluster all
run :func:`run_plan_job`; maps arrive as typed references
(:mod:`trailerplan.maps.refs`). Input errors come back as plain data,
``{"error": ...}``, so the server maps them without unpickling exception types.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from trailerplan.errors import InvalidInputError, error_info
from trailerplan.kinematics.train import train_from_mapping
from trailerplan.maps.geometry import GeometryCache
from trailerplan.maps.model import MapLimits
from trailerplan.maps.refs import load_map_ref, ref_to_dict
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.heuristic import HeuristicCache
from trailerplan.planner.plan import Progress, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

__all__ = [
    "WorkerState",
    "init_worker",
    "run_plan_job",
    "worker_state",
]

class WorkerState:
    """Per-process state of a planning worker: its map geometry cache and limits.

    One instance lives in each worker process (set by :func:`init_worker`); the
    server process itself holds none.
    """

    current: WorkerState | None = None

    def __init__(self, limits: MapLimits):
        self.limits = limits
        self.cache = GeometryCache(capacity=6)
        self.heuristics = HeuristicCache(capacity=6)


def init_worker(limits: MapLimits) -> None:
    """Process-pool initializer: build this worker's state."""
    WorkerState.current = WorkerState(limits)


def _error(exc: InvalidInputError) -> dict[str, Any]:
    return {"error": error_info(exc)}


def worker_state() -> WorkerState:
    """The worker state of this process (default limits in a worker that ran no initializer)."""
    if WorkerState.current is None:  # a Dask worker, which ran no initializer
        init_worker(MapLimits())
    assert WorkerState.current is not None
    return WorkerState.current


def run_plan_job(job: dict[str, Any], cancel: Any = None, progress: Any = None) -> dict[str, Any]:
    """Plan one request in a worker process.

    Args:
        job: ``map`` (a reference for :func:`load_map_ref`), ``train`` (spec
            mapping), ``start``, ``goal``, ``options`` (keyword dicts).
        cancel: An event-like object (``is_set()``) that cancels the search.
        progress: A mapping (a manager's dict) the worker keeps up to date:
            ``stage``, ``elapsed_s``, ``motions_tried``, ``best_length_m``.

    Returns:
        ``{"ok": plan_doc}``, ``{"error": {...}}`` for input errors (so the
        server maps them without unpickling exception types), or
        ``{"cancelled": True}`` if cancelled before it began.
    """
    state = worker_state()
    report = _reporter(progress)
    report(Progress("loading", 0.0, 0))
    if cancel is not None and cancel.is_set():
        return {"cancelled": True}  # while it waited for a worker: nothing to plan
    try:
        grid_map = load_map_ref(job["map"], state.limits)  # a maprefs.MapRef
        train = train_from_mapping(job["train"], source="train")
        start = Start(**job["start"])
        goal = Goal(**job["goal"])
        options = PlanOptions(**job["options"])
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
            train,
            start,
            goal,
            options,
            cache=state.cache,
            should_stop=should_stop,
            progress=report,
            heuristics=state.heuristics,
        )
        doc = plan_to_dict(result)
        doc["inputs"]["map"]["ref"] = ref_to_dict(job["map"])
        return {"ok": doc}
    except InvalidInputError as exc:
        return _error(exc)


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
