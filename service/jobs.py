"""What a planning worker process runs, and how it finds maps and trains.

Both the HTTP service (in its worker processes) and the CLI's callers use
:func:`load_map_ref` so that a stored map is read the same way everywhere.
"""

from __future__ import annotations

import base64
import json
import tempfile
import time
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidInputError
from trailerplan.kinematics.train import train_from_mapping
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.maps.model import GridMap, MapLimits
from trailerplan.maps.ros import load_ros_map
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.plan import plan
from trailerplan.planner.problem import Goal, PlanOptions, Start

__all__ = ["WorkerState", "init_worker", "load_map_ref", "run_plan_job"]


def load_map_ref(ref: dict[str, Any], limits: MapLimits) -> GridMap:
    """A map from a job's reference: ``{"bundled": NAME}``, ``{"geojson": DOC}`` or stored files."""
    if "bundled" in ref:
        return load_map(ref["bundled"], limits)
    if "path" in ref:
        return load_map(ref["path"], limits)
    if "geojson" in ref:
        return layout_from_geojson(
            ref["geojson"], limits, name=ref.get("name", "inline"), source=ref.get("source", "inline")
        )
    files = ref["files"]
    if ref["kind"] == "geojson":
        m = layout_from_geojson(
            json.loads(files["layout.geojson"]), limits, name=ref["name"], source=ref["source"]
        )
        return m
    with tempfile.TemporaryDirectory() as tmp:
        yaml_path = Path(tmp) / "map.yaml"
        yaml_path.write_text(files["map.yaml"])
        for fname, data in files.items():
            if fname != "map.yaml":
                (Path(tmp) / fname).write_bytes(base64.b64decode(data))
        from dataclasses import replace

        return replace(load_ros_map(yaml_path, limits, name=ref["name"]), source=ref["source"])


class WorkerState:
    """Per-process state of a planning worker: its map geometry cache and limits.

    One instance lives in each worker process (set by :func:`init_worker`); the
    server process itself holds none.
    """

    current: WorkerState | None = None

    def __init__(self, limits: MapLimits):
        self.limits = limits
        self.cache = GeometryCache(capacity=6)


def init_worker(limits: MapLimits) -> None:
    """Process-pool initializer: build this worker's state."""
    WorkerState.current = WorkerState(limits)


def run_plan_job(job: dict[str, Any], cancel: Any = None) -> dict[str, Any]:
    """Plan one request in a worker process.

    Args:
        job: ``map`` (a reference for :func:`load_map_ref`), ``train`` (spec
            mapping), ``start``, ``goal``, ``options`` (keyword dicts).
        cancel: An event-like object (``is_set()``) that cancels the search.

    Returns:
        ``{"ok": plan_doc}`` or ``{"error": {...}}`` for input errors, so the
        server maps them without unpickling exception types.
    """
    if WorkerState.current is None:  # a Dask worker, which ran no initializer
        init_worker(MapLimits())
    state = WorkerState.current
    assert state is not None
    try:
        grid_map = load_map_ref(job["map"], state.limits)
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

        result = plan(grid_map, train, start, goal, options, cache=state.cache, should_stop=should_stop)
        doc = plan_to_dict(result)
        doc["inputs"]["map"]["ref"] = {k: v for k, v in job["map"].items() if k != "files"}
        return {"ok": doc}
    except InvalidInputError as exc:
        return {
            "error": {
                "type": type(exc).__name__,
                "message": str(exc),
                "field": exc.field,
                "problem": exc.problem,
                "vehicle": getattr(exc, "vehicle", None),
            }
        }
