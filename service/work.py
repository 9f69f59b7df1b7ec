"""The service's own worker functions: map uploads and pictures, run in the planning pool.

Planning itself is :func:`trailerplan.fleet.jobs.run_plan_job`, shared with
the batch runner and Dask. An upload's answer is an :class:`UploadOutcome`
(frozen, picklable): the checked map, or its input error as data, so the server
maps it without unpickling exception types.

An upload runs on a budget: ``cpu_s`` seconds of the worker's CPU (the
``upload_cpu_s`` setting) and the worker's address-space cap. Past either it
is answered as an input error naming the upload, and the worker serves on.
It is not replaced: ``concurrent.futures`` can retire one worker cleanly only
through ``max_tasks_per_child``, which counts every task, and losing a worker
any other way breaks the whole pool and every request in it. Nothing is left
behind to replace it for: the budget unwinds the job like any exception, an
upload fills none of the worker's caches, and its arrays go with its frames
(the worker's resident memory is back where it was: tests/service/test_hostile.py).
"""

from __future__ import annotations

import base64
import signal
import threading
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trailerplan.errors import ErrorInfo, InvalidInputError, InvalidMapError, error_info
from trailerplan.fleet.jobs import worker_state
from trailerplan.maps.geometry import build_geometry
from trailerplan.maps.layout import layout_from_bytes
from trailerplan.maps.model import Zone
from trailerplan.maps.refs import MapRef, load_map_ref
from trailerplan.maps.ros import ros_map_from_bytes
from trailerplan.maps.summary import map_summary
from trailerplan.maps.zones import MapRules

__all__ = [
    "UploadOutcome",
    "UploadedMap",
    "geojson_upload_job",
    "map_image_job",
    "map_zones_job",
    "render_plan_job",
    "ros_upload_job",
]

# Longest file name kept from a multipart upload; anything odd is replaced.
_MAX_FILENAME = 100
# Largest map_server YAML accepted: the real ones are a few lines, and PyYAML (pure
# Python) would spend seconds on the 20 MB a request body may hold.
_MAX_MAP_YAML = 64 * 1024


@dataclass(frozen=True, slots=True)
class UploadedMap:
    """An uploaded map, decoded and checked: its summary (as ``GET /maps`` shows it) and its files."""

    summary: Mapping[str, Any]
    files: Mapping[str, str]


@dataclass(frozen=True, slots=True)
class UploadOutcome:
    """How an upload ended: the map, or the input error that refused it."""

    map: UploadedMap | None = None
    error: ErrorInfo | None = None


def _error(exc: InvalidInputError) -> UploadOutcome:
    return UploadOutcome(error=error_info(exc))


class _OverBudget(BaseException):
    """Raised inside a job when its CPU budget is spent.

    A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except Exception``
    in a library the job calls can swallow it.
    """


class _Budget:
    # Whether a budget is running: a SIGPROF outside one (late, after the timer was
    # stopped) is ignored rather than raised into whatever the worker does next.
    active = False


def _on_sigprof(signum: int, frame: object) -> None:
    if _Budget.active:
        _Budget.active = False
        raise _OverBudget


@contextmanager
def _cpu_budget(seconds: float | None) -> Iterator[None]:
    """Raise :class:`_OverBudget` in the block once it has used ``seconds`` of this process's CPU.

    ``ITIMER_PROF`` counts the process's CPU time (user and system, all threads)
    and signals once. Python runs the handler between bytecodes, so a single
    long call into C (one numpy operation, one zlib call) finishes first; the
    sizes checked before each step keep those calls short. Signals reach only
    the main thread: elsewhere (a Dask worker's thread) the block runs unbudgeted.
    """
    if not seconds or threading.current_thread() is not threading.main_thread():
        yield
        return
    if signal.getsignal(signal.SIGPROF) is not _on_sigprof:
        # Installed for good: SIGPROF's default action would end the worker.
        signal.signal(signal.SIGPROF, _on_sigprof)
    _Budget.active = True
    signal.setitimer(signal.ITIMER_PROF, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_PROF, 0)
        _Budget.active = False


def _memory_cap() -> str:
    import resource  # POSIX, like the cap itself (pool.guard_worker)

    cap = resource.getrlimit(resource.RLIMIT_AS)[0]
    return "no cap" if cap == resource.RLIM_INFINITY else f"{cap // (1024 * 1024)} MiB"


def _budgeted(work: Callable[[], UploadedMap], cpu_s: float | None, field: str) -> UploadOutcome:
    """``work()`` within the upload budget; an input error, or the budget spent, as the outcome's error."""
    spent = None
    try:
        with _cpu_budget(cpu_s):
            return UploadOutcome(map=work())
    except InvalidInputError as exc:
        return _error(exc)
    except _OverBudget:
        spent = f"more than the {cpu_s:g} s of CPU an upload may use (TRAILERPLAN_UPLOAD_CPU_S)"
    except MemoryError:
        spent = f"more memory than a worker may use ({_memory_cap()}: TRAILERPLAN_WORKER_MEMORY_MB)"
    # Answered here, past the except clauses: the traceback, and with it the frames
    # holding the job's arrays, is gone by now.
    return _error(InvalidMapError(f"decoding and checking this map needs {spent}", field=field))


def geojson_upload_job(body: bytes, cpu_s: float | None = None) -> UploadOutcome:
    """Parse and validate an uploaded GeoJSON layout (in a worker), within ``cpu_s`` of CPU.

    Returns:
        The checked map, or the input error.
    """

    def work() -> UploadedMap:
        m = layout_from_bytes(body, worker_state().limits, name=None, source="upload", field="body")
        summary = map_summary(m, build_geometry(m), labels=True)
        # It parsed as UTF-8 JSON, so the text decodes; stored as sent.
        return UploadedMap(summary, {"layout.geojson": body.decode("utf-8")})

    return _budgeted(work, cpu_s, "body")


def _image_name(given: str | None, data: bytes) -> str:
    name = Path(str(given or "")).name
    ok = 0 < len(name) <= _MAX_FILENAME and name.isprintable() and name not in (".", "..")
    ok = ok and all(c.isalnum() or c in "-_." for c in name)
    if ok:
        return name
    return "map.png" if data[:8] == b"\x89PNG\r\n\x1a\n" else "map.pgm"


def ros_upload_job(
    yaml_bytes: bytes,
    image_bytes: bytes,
    image_name: str | None,
    name: str,
    cpu_s: float | None = None,
    rules: MapRules | None = None,
) -> UploadOutcome:
    """Decode and validate an uploaded map_server YAML and image (in a worker), within ``cpu_s`` of CPU.

    Returns:
        The checked map, or the input error; messages name
        ``yaml`` or ``image``, never a temporary path.
    """
    if len(yaml_bytes) > _MAX_MAP_YAML:
        return _error(
            InvalidMapError(f"is over {_MAX_MAP_YAML} bytes; a map_server YAML is a few lines", field="yaml")
        )

    def work() -> UploadedMap:
        # The upload's image is the map's image, whatever file name the YAML gives.
        limits = worker_state().limits
        m = ros_map_from_bytes(yaml_bytes, lambda _: image_bytes, limits, name=name, source="yaml")
        if rules is not None:
            m = rules.apply(m, limits)  # checked now, so that a stored map always loads
        summary = {**map_summary(m, build_geometry(m), labels=True), "source": "upload"}
        image = _image_name(image_name, image_bytes)
        files = {"map.yaml": yaml_bytes.decode("utf-8"), image: base64.b64encode(image_bytes).decode()}
        files.update(rules.to_files() if rules is not None else {})
        return UploadedMap(summary, files)

    # The YAML is small (above), so a spent budget is the image's doing.
    return _budgeted(work, cpu_s, "image")


def render_plan_job(ref: MapRef, doc: dict[str, Any]) -> bytes:
    """Draw a plan document on its map as PNG bytes (in a worker)."""
    import io

    from trailerplan.planner.document import plan_from_dict
    from trailerplan.render.plot import render_plan

    buf = io.BytesIO()
    render_plan(load_map_ref(ref, worker_state().limits), plan_from_dict(doc), buf)
    return buf.getvalue()


def map_zones_job(ref: MapRef) -> tuple[Zone, ...]:
    """The map's traffic rules (in a worker: a stored scan takes a decode)."""
    return load_map_ref(ref, worker_state().limits).zones


def map_image_job(ref: MapRef) -> bytes:
    """The map's cells as a PNG (in a worker): see :func:`trailerplan.render.mapimage.map_png`."""
    from trailerplan.render.mapimage import map_png

    return map_png(load_map_ref(ref, worker_state().limits))
