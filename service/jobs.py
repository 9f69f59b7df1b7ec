"""What a worker process runs: planning, map uploads, pictures.

The HTTP service's pool, the batch runner's local pool and a Dask cluster all
run these same functions; maps arrive as typed references
(:mod:`trailerplan.service.maprefs`). Input errors come back as plain data,
``{"error": ...}``, so the server maps them without unpickling exception types.
"""

from __future__ import annotations

import base64
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidInputError, error_info
from trailerplan.kinematics.train import train_from_mapping
from trailerplan.maps.geometry import GeometryCache, build_geometry
from trailerplan.maps.layout import layout_from_bytes
from trailerplan.maps.model import MapLimits
from trailerplan.maps.ros import ros_map_from_bytes
from trailerplan.planner.document import plan_to_dict
from trailerplan.planner.heuristic import HeuristicCache
from trailerplan.planner.plan import Progress, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start
from trailerplan.service.maprefs import MapRef, load_map_ref, ref_to_dict
from trailerplan.service.serialize import map_summary

__all__ = [
    "WorkerState",
    "geojson_upload_job",
    "init_worker",
    "map_image_job",
    "render_plan_job",
    "ros_upload_job",
    "run_plan_job",
]

# Longest file name kept from a multipart upload; anything odd is replaced.
_MAX_FILENAME = 100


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


def _state() -> WorkerState:
    if WorkerState.current is None:  # a Dask worker, which ran no initializer
        init_worker(MapLimits())
    assert WorkerState.current is not None
    return WorkerState.current


def geojson_upload_job(body: bytes) -> dict[str, Any]:
    """Parse and validate an uploaded GeoJSON layout (in a worker).

    Returns:
        ``{"ok": (summary, files)}`` or ``{"error": {...}}``.
    """
    try:
        m = layout_from_bytes(body, _state().limits, name=None, source="upload", field="body")
        summary = map_summary(m, build_geometry(m))
        # It parsed as UTF-8 JSON, so the text decodes; stored as sent.
        return {"ok": (summary, {"layout.geojson": body.decode("utf-8")})}
    except InvalidInputError as exc:
        return _error(exc)


def _image_name(given: str | None, data: bytes) -> str:
    name = Path(str(given or "")).name
    ok = 0 < len(name) <= _MAX_FILENAME and name.isprintable() and name not in (".", "..")
    ok = ok and all(c.isalnum() or c in "-_." for c in name)
    if ok:
        return name
    return "map.png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "map.pgm"


def ros_upload_job(
    yaml_bytes: bytes, image_bytes: bytes, image_name: str | None, name: str
) -> dict[str, Any]:
    """Decode and validate an uploaded map_server YAML and image (in a worker).

    Returns:
        ``{"ok": (summary, files)}`` or ``{"error": {...}}``; messages name
        ``yaml`` or ``image``, never a temporary path.
    """
    try:
        # The upload's image is the map's image, whatever file name the YAML gives.
        m = ros_map_from_bytes(yaml_bytes, lambda _: image_bytes, _state().limits, name=name, source="yaml")
        summary = {**map_summary(m, build_geometry(m)), "source": "upload"}
        image = _image_name(image_name, image_bytes)
        files = {"map.yaml": yaml_bytes.decode("utf-8"), image: base64.b64encode(image_bytes).decode()}
        return {"ok": (summary, files)}
    except InvalidInputError as exc:
        return _error(exc)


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
    state = _state()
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


def render_plan_job(ref: MapRef, doc: dict[str, Any]) -> bytes:
    """Draw a plan document on its map as PNG bytes (in a worker)."""
    import io

    from trailerplan.planner.document import plan_from_dict
    from trailerplan.service.plot import render_plan

    buf = io.BytesIO()
    render_plan(load_map_ref(ref, _state().limits), plan_from_dict(doc), buf)
    return buf.getvalue()


def map_image_job(ref: MapRef) -> bytes:
    """The map's cells as a PNG (in a worker): see :func:`trailerplan.service.mapimage.map_png`."""
    from trailerplan.service.mapimage import map_png

    return map_png(load_map_ref(ref, _state().limits))
