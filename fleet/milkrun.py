"""Milk runs end to end, for the CLI and the service alike: tour files, the tour job, the ordering.

:func:`run_tour_job` is the worker function (typed in and out, as every pool
function is); :func:`order_tour` computes the matrix over the tour's stops on a
runner and reorders them; :func:`load_tour_file` reads and validates a tour file.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import ErrorInfo, InvalidInputError, InvalidRequestError, error_info
from trailerplan.fleet.batch import MissionRunner
from trailerplan.fleet.jobs import PlanDocument, worker_state
from trailerplan.fleet.matrix import MatrixCache, compute_matrix, optimise_tour, tour_points
from trailerplan.fleet.tours import Tour, plan_tour, tour_from_doc
from trailerplan.kinematics.train import Train, as_train
from trailerplan.maps.model import DEFAULT_LIMITS, GridMap
from trailerplan.maps.refs import BundledMap, MapFile, MapRef, load_map_ref, ref_to_dict
from trailerplan.maps.stations import Station
from trailerplan.planner.problem import PlanOptions

__all__ = [
    "MapStations",
    "TourJob",
    "TourOutcome",
    "load_tour_file",
    "map_stations_job",
    "order_tour",
    "run_tour_job",
    "tour_job_from_doc",
]


@dataclass(frozen=True, slots=True)
class TourJob:
    """A validated tour to plan in a worker: the map by reference, the train, the tour, the options."""

    map: MapRef
    train: Train
    tour: Tour
    options: PlanOptions


@dataclass(frozen=True, slots=True)
class TourOutcome:
    """``solved`` (with the document), ``no_path`` (naming the stop), or ``invalid`` (with the error)."""

    status: Literal["solved", "no_path", "invalid"]
    document: PlanDocument | None = None
    error: ErrorInfo | None = None
    failed_stop: int | None = None
    reason: str = ""


def run_tour_job(job: TourJob) -> TourOutcome:
    """Plan a tour in a worker process (its plan caches kept between jobs)."""
    state = worker_state()
    try:
        grid_map = load_map_ref(job.map, state.limits)
        result = plan_tour(grid_map, job.train, job.tour, job.options, caches=state.caches)
    except InvalidInputError as exc:
        return TourOutcome("invalid", error=error_info(exc))
    if result.status != "solved":
        return TourOutcome("no_path", failed_stop=result.failed_stop, reason=result.reason)
    result.document["inputs"]["map"]["ref"] = ref_to_dict(job.map)
    return TourOutcome("solved", result.document)


@dataclass(frozen=True, slots=True)
class MapStations:
    """A map's content hash and stations (what the server needs of a map to set up a tour or matrix)."""

    content_hash: str
    stations: tuple[Station, ...] = ()
    error: ErrorInfo | None = None


def map_stations_job(ref: MapRef) -> MapStations:
    """Load a map in a worker and return its hash and stations (or the error)."""
    try:
        m = load_map_ref(ref, worker_state().limits)
    except InvalidInputError as exc:
        return MapStations("", error=error_info(exc))
    return MapStations(m.content_hash, m.stations)


def order_tour(
    job: TourJob, map_hash: str, runner: MissionRunner, cache: MatrixCache | None = None
) -> tuple[TourJob, dict[str, Any]]:
    """The job with its stops in the best order by the train-aware matrix (for ``order: optimise``)."""
    points = tour_points(job.train, job.tour)
    matrix = compute_matrix(job.map, map_hash, job.train, points, job.options, runner, cache=cache)
    tour, report = optimise_tour(job.tour, matrix)
    return TourJob(job.map, job.train, tour, job.options), report


def tour_job_from_doc(doc: Any, map_ref: MapRef, stations: Sequence[Station], train: Train) -> TourJob:
    """The job of a tour document whose map (its stations) and train are already resolved."""
    tour, settings = tour_from_doc(doc, stations, train)
    return TourJob(map_ref, train, tour, PlanOptions(**settings))


def load_tour_file(path: str | Path) -> tuple[TourJob, GridMap]:
    """Read a tour file (YAML or JSON): ``map``, ``train`` (a file or a spec) and the tour.

    Raises:
        InvalidInputError: naming the file and field (unknown stations list the closest).
    """
    src = str(path)
    doc = parse_text(read_bytes(Path(path), InvalidRequestError), "yaml", InvalidRequestError, source=src)
    try:
        if not isinstance(doc, dict):
            raise InvalidRequestError("must be a mapping with map, train, start and stops")
        for key in ("map", "train"):
            if key not in doc:
                raise InvalidRequestError("is required", field=key)
        raw_map = doc["map"]
        if not isinstance(raw_map, str) or not 0 < len(raw_map) <= 4096:
            raise InvalidRequestError("must be a bundled map's name or a map file", field="map")
        from trailerplan.maps.bundled import BUNDLED

        base = Path(path).parent
        ref: MapRef = (
            BundledMap(raw_map)
            if any(b.name == raw_map for b in BUNDLED)
            else MapFile(str((base / raw_map).resolve()))
        )
        grid_map = load_map_ref(ref, DEFAULT_LIMITS)
        raw_train = doc["train"]
        if isinstance(raw_train, str):
            raw_train = base / raw_train if not Path(raw_train).is_absolute() else Path(raw_train)
        train = as_train(raw_train)
        return tour_job_from_doc(doc, ref, grid_map.stations, train), grid_map
    except InvalidInputError as exc:
        if exc.source is None:
            exc.source = src
            exc.args = (exc._compose(),)
        raise
