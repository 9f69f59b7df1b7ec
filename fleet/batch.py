"""``trailerplan batch``: plan every mission and tour of a fleet file, locally or on a Dask cluster.

Each finished mission is written at once (atomically) to ``OUT/plans/<name>.json``
(``<name>`` a digest of the mission's id, see :func:`mission_file`; the id is
inside the record, and ``summary.json`` lists every mission's file) with a hash
of its inputs; a second run with the same ``OUT`` keeps every mission whose
inputs are unchanged, so an interrupted batch loses nothing it finished. At the
end come ``summary.json`` (with the pairs of missions whose swept footprints
overlap), ``summary.csv``, ``footprints.geojson`` and ``report.html`` (a
self-contained page: every corridor on the map, the conflicts, and each mission
to inspect and animate).
Missions run through the same worker function as the HTTP service
(:func:`trailerplan.fleet.jobs.run_plan_job`), which calls the same ``plan()`` as the CLI.

A fleet may hold ``tours:`` (milk runs, the schema of ``trailerplan tour`` files,
each with an ``id``, a ``train`` of the fleet's and ``depart_at``/``priority`` as a
mission has) beside its ``missions:``. Each tour is planned as one drive by
:func:`trailerplan.fleet.milkrun.run_tour_job`, written to the same folder as a
mission is, and counted in the conflicts in time: a tour occupies its stops'
floor through every dwell.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

from trailerplan._parse import parse_text, read_bytes
from trailerplan.errors import InvalidInputError, InvalidRequestError, check_label, shown, suggest, unknown
from trailerplan.fleet.admission import Admission
from trailerplan.fleet.jobs import JobOutcome, PlanJob, dask_map, local_map, run_plan_job
from trailerplan.fleet.tours import TOUR_KEYS
from trailerplan.kinematics.train import Train, load_train
from trailerplan.maps.bundled import BUNDLED, load_map
from trailerplan.maps.model import MapLimits
from trailerplan.maps.refs import BundledMap, MapFile, MapRef, load_map_ref
from trailerplan.planner.document import COORDINATE_SYSTEM, union_feature
from trailerplan.planner.problem import SETTINGS, Goal, Start, split_settings

if TYPE_CHECKING:  # milkrun imports this module: its types only, for the annotations
    from trailerplan.fleet.milkrun import TourJob, TourOutcome

__all__ = [
    "BatchOptions",
    "Fleet",
    "FleetError",
    "Mission",
    "MissionRunner",
    "Problem",
    "TourMission",
    "TourRunner",
    "atomic_write",
    "dask_runner",
    "fleet_from_doc",
    "load_fleet",
    "local_runner",
    "mission_conflicts",
    "mission_file",
    "result_record",
    "run_batch",
    "write_outputs",
]

_MISSION_KEYS = {"id", "train", "start", "goal", "options", "depart_at", "priority"}
DEFAULT_TIME_MARGIN_S = 5.0
# Settable per mission and in ``defaults``: the one table every front end reads.
_OPTION_KEYS = {s.name for s in SETTINGS}


@dataclass(frozen=True, slots=True)
class Problem:
    """One error of a fleet: the field at fault (``mission ID.start``, ``trains.t3``, ...) and what is wrong.

    Ids and names in ``field`` are labels (printable, at most 64 characters); values
    in ``message`` are shown bounded (:func:`~trailerplan.errors.shown`).
    """

    field: str | None
    message: str

    def __str__(self) -> str:
        return f"{self.field}: {self.message}" if self.field else self.message


class FleetError(InvalidRequestError):
    """A fleet file with one or more errors; ``problems`` lists each, naming the mission and field."""

    def __init__(self, source: str, problems: list[Problem]):
        self.problems = problems
        super().__init__(f"{len(problems)} error(s): " + "; ".join(map(str, problems)), source=source)


@dataclass(frozen=True, slots=True)
class Mission:
    """One mission of a fleet: its job, when it may leave, and who gives way."""

    id: str
    job: PlanJob
    depart_at: float = 0.0
    priority: int = 0


@dataclass(frozen=True, slots=True)
class TourMission:
    """One tour of a fleet: its job (:class:`~trailerplan.fleet.milkrun.TourJob`), departure and priority."""

    id: str
    job: TourJob
    depart_at: float = 0.0
    priority: int = 0


@dataclass(frozen=True, slots=True)
class Fleet:
    """A validated fleet file: its missions, each with its job for :func:`run_plan_job`, and its tours."""

    source: str
    map_name: str
    missions: tuple[Mission, ...]
    time_margin_s: float = DEFAULT_TIME_MARGIN_S
    tours: tuple[TourMission, ...] = ()

    @property
    def jobs(self) -> tuple[tuple[str, PlanJob], ...]:
        """``(mission id, job)`` in fleet order."""
        return tuple((m.id, m.job) for m in self.missions)

    @property
    def entries(self) -> tuple[Mission | TourMission, ...]:
        """Every mission, then every tour: the order of the summary's rows and of the schedule."""
        return (*self.missions, *self.tours)

    @property
    def map_ref(self) -> MapRef | None:
        """The fleet's one map (``None`` for a fleet of nothing)."""
        return self.entries[0].job.map if self.entries else None


@dataclass(frozen=True, slots=True)
class BatchOptions:
    """What a batch writes beyond the plans and the summary.

    Attributes:
        png: A picture per mission and one of all corridors.
        vda5050: Also write every solved mission's order in this VDA 5050 version.
        resolve: Delay later missions (by priority) by the least that removes every conflict.
        time_margin: Safety margin (s) between two trains on one floor (``None``: the fleet's).
    """

    png: bool = False
    vda5050: str | None = None
    resolve: bool = False
    time_margin: float | None = None


_FLEET_KEYS = {"map", "trains", "missions", "tours", "defaults", "time_margin_s"}
# A tour entry: the tour file's keys (start, stops, ...) and a mission's own.
_TOUR_OWN_KEYS = {"id", "train", "depart_at", "priority"}
_TOUR_KEYS = _TOUR_OWN_KEYS | TOUR_KEYS
# A fleet file read by the CLI: the domain's own ranges, no server's limits.
LOCAL = Admission()
# Clock range of depart_at (s) and of the safety margin between two trains on one floor (s).
MAX_DEPART_S = 7 * 24 * 3600.0
MAX_TIME_MARGIN_S = 3600.0


# At most this many unknown keys are named per mapping (a hostile document may have a million).
_MAX_UNKNOWN_NAMED = 5


def _entries(
    raw: list[Any], section: str, kind: str, duplicate: str, seen: set[str], problems: list[Problem]
) -> Iterator[tuple[int, str, dict[str, Any]]]:
    """``(index, id, entry)`` of each mapping in ``raw`` with a valid id not ``seen`` before.

    The others are said in ``problems`` (``section[i]`` when it has no id yet, ``kind ID``
    after) and skipped; each id yielded is added to ``seen``, which missions and tours share.
    """
    for i, entry in enumerate(raw):
        where = f"{section}[{i}]"
        if not isinstance(entry, dict):
            problems.append(Problem(where, "must be a mapping"))
            continue
        try:
            ident = check_label(entry.get("id"), f"{where}.id")
        except InvalidInputError as exc:
            problems.append(Problem(exc.field, exc.problem))
            continue
        if ident in seen:
            problems.append(Problem(f"{kind} {ident}", duplicate))
            continue
        seen.add(ident)
        yield i, ident, entry


def _known_train(
    ref: Any, where: str, trains: Mapping[str, Any], names: Collection[str], problems: list[Problem]
) -> TypeGuard[str]:
    """Whether ``ref`` names a valid train of the fleet; an unknown name is said in ``problems``.

    A known name whose spec is invalid was said where the trains were read: not again here.
    """
    if isinstance(ref, str) and ref in trains:
        return True
    if not isinstance(ref, str) or ref not in names:
        problems.append(Problem(f"{where}.train", f"unknown train {shown(ref)}{suggest(ref, names)}"))
    return False


def _unknown_keys(doc: dict[Any, Any], allowed: set[str], where: str) -> list[Problem]:
    extra = sorted(map(str, set(doc) - allowed))
    named = [Problem(where or None, unknown("key", k, allowed)) for k in extra[:_MAX_UNKNOWN_NAMED]]
    if len(extra) > _MAX_UNKNOWN_NAMED:
        named.append(Problem(where or None, f"and {len(extra) - _MAX_UNKNOWN_NAMED} more unknown keys"))
    return named


def _pose(value: Any, where: str, problems: list[Problem]) -> list[float] | None:
    if (
        not isinstance(value, list)
        or len(value) != 3
        or not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        problems.append(Problem(where, f"must be [x, y, yaw] of finite numbers, got {shown(value)}"))
        return None
    return [float(v) for v in value]


def _field_of(where: str, exc: InvalidInputError) -> Problem:
    """A domain error inside a mission (``options.seed``, ``goal.x``) as a problem of that mission's field."""
    return Problem(f"{where}.{exc.field}" if exc.field else where, exc.problem)


def mission_file(ident: str) -> str:
    """The file of a mission's record in a batch folder, relative to it: ``plans/<digest>.json``.

    Named by a digest of the id, never by the id itself: an id is the user's text
    (spaces, dots, 64 characters of anything printable) and no file name should be.
    The id is inside the record, and ``summary.json`` lists each mission's file.

    >>> mission_file("dock-run")
    'plans/21ba97d1b32bee7f.json'
    """
    return f"plans/{hashlib.sha256(ident.encode()).hexdigest()[:16]}.json"


def load_fleet(path: str | Path, admission: Admission = LOCAL) -> Fleet:
    """Read and validate a fleet file (YAML or JSON); every error is collected, not just the first.

    Raises:
        FleetError: naming each mission and field that is wrong.
    """
    path = Path(path)
    src = str(path)
    raw = read_bytes(path, InvalidRequestError)
    doc = parse_text(raw, "yaml", InvalidRequestError, source=src, label="YAML/JSON")
    return fleet_from_doc(doc, src, path.parent, admission)


def fleet_from_doc(doc: Any, src: str, folder: Path | None, admission: Admission = LOCAL) -> Fleet:
    """Validate a parsed fleet document; every error is collected, not just the first.

    Args:
        doc: The parsed document (the fleet file's YAML, or ``POST /batches``' JSON).
        src: Named in messages.
        folder: Where relative map and train paths are read from; ``None`` (over
            HTTP) allows only bundled maps and inline train specs.
        admission: The limits every mission is admitted under (the server's own:
            the same time limits and trains as ``POST /plan``), and the most missions
            (checked before any is read).

    Raises:
        FleetError: naming each mission and field that is wrong.
    """
    if not isinstance(doc, dict):
        raise InvalidRequestError("must be a mapping with map, trains, missions", source=src)
    most = admission.max_missions
    for part in ("missions", "tours", "trains"):
        # Sizes first, before any of the work they would cause.
        if most is not None and isinstance(doc.get(part), list | dict) and len(doc[part]) > most:
            raise FleetError(src, [Problem(part, f"{len(doc[part])} {part}, over the limit of {most}")])
    if most is not None:
        both = sum(len(doc[p]) for p in ("missions", "tours") if isinstance(doc.get(p), list))
        if both > most:
            raise FleetError(src, [Problem("tours", f"{both} missions and tours, over the limit of {most}")])
    problems: list[Problem] = []
    problems.extend(_unknown_keys(doc, _FLEET_KEYS, ""))
    map_ref: MapRef | None = None
    raw_map = doc.get("map", "")
    map_name = raw_map if isinstance(raw_map, str) else ""
    if not isinstance(raw_map, str):
        problems.append(Problem("map", f"must be a bundled map's name or a path, got {shown(raw_map)}"))
    elif not map_name:
        problems.append(Problem("map", "is required (a bundled name or a path)"))
    elif any(b.name == map_name for b in BUNDLED):
        map_ref = BundledMap(map_name)
    elif folder is None:
        problems.append(
            Problem(
                "map",
                "over HTTP a fleet's map must be a bundled one"
                + suggest(map_name, [b.name for b in BUNDLED]),
            )
        )
    else:
        map_path = (folder / map_name).resolve()
        try:
            load_map(map_path)
            map_ref = MapFile(str(map_path))
        except InvalidInputError as exc:
            problems.append(Problem("map", str(exc)))
    trains: dict[str, Train] = {}
    names: set[str] = set()  # every valid train name, whether its spec is valid or not
    raw_trains = doc.get("trains")
    if not isinstance(raw_trains, dict) or not raw_trains:
        problems.append(Problem("trains", "must map names to train files or inline specs"))
        raw_trains = {}
    for i, (name, spec) in enumerate(raw_trains.items()):
        try:
            check_label(name, "trains")
        except InvalidInputError as exc:
            problems.append(Problem("trains", f"name {i + 1}: {exc.problem}"))
            continue
        names.add(name)
        where = f"trains.{name}"
        if isinstance(spec, str) and folder is None:
            problems.append(Problem(where, "over HTTP a train must be an inline spec, not a file name"))
            continue
        try:
            if isinstance(spec, str) and folder is not None:
                trains[name] = load_train(folder / spec, max_trailers=admission.max_trailers)
            else:
                trains[name] = admission.train(spec)
        except InvalidInputError as exc:
            problems.append(_field_of(where, exc) if exc.source is None else Problem(where, str(exc)))
    defaults = doc.get("defaults") or {}
    if not isinstance(defaults, dict):
        problems.append(
            Problem("defaults", f"must be a mapping of options ({', '.join(sorted(_OPTION_KEYS))})")
        )
        defaults = {}
    elif set(defaults) - _OPTION_KEYS:
        problems.extend(_unknown_keys(defaults, _OPTION_KEYS, "defaults"))
        defaults = {}
    missions = doc.get("missions", [])
    raw_tours = doc.get("tours", [])
    if not isinstance(raw_tours, list):
        problems.append(Problem("tours", "must be a list of tours"))
        raw_tours = []
    if not isinstance(missions, list) or not (missions or raw_tours):
        problems.append(Problem("missions", "must be a non-empty list (or give tours)"))
        missions = []
    margin = _seconds(
        doc.get("time_margin_s", DEFAULT_TIME_MARGIN_S), "time_margin_s", MAX_TIME_MARGIN_S, problems
    )
    built: list[Mission] = []
    seen: set[str] = set()
    for _i, ident, m in _entries(missions, "missions", "mission", "duplicate id", seen, problems):
        where = f"mission {ident}"
        problems.extend(_unknown_keys(m, _MISSION_KEYS, where))
        ref = m.get("train")
        if not _known_train(ref, where, trains, names, problems):
            continue
        start = _pose(m.get("start"), f"{where}.start", problems)
        goal = _pose(m.get("goal"), f"{where}.goal", problems)
        own = m.get("options") or {}
        if not isinstance(own, dict):
            problems.append(Problem(f"{where}.options", "must be a mapping"))
            continue
        opts = {**defaults, **own}
        if set(opts) - _OPTION_KEYS:
            problems.extend(_unknown_keys(opts, _OPTION_KEYS, f"{where}.options"))
            continue
        depart = _seconds(m.get("depart_at", 0.0), f"{where}.depart_at", MAX_DEPART_S, problems)
        priority = m.get("priority", i)
        if isinstance(priority, bool) or not isinstance(priority, int) or not -(10**6) <= priority <= 10**6:
            problems.append(
                Problem(
                    f"{where}.priority",
                    f"must be an integer in ±1000000 (lower goes first), got {shown(priority)}",
                )
            )
            continue
        if start is None or goal is None or depart is None or map_ref is None:
            continue
        try:
            # The same admission as POST /plan: the server's time limits, default and maximum.
            goal_kw, options = admission.options(opts)
            job = PlanJob(
                map_ref,
                trains[ref],
                Start(start[0], start[1], start[2]),
                Goal(goal[0], goal[1], goal[2], **goal_kw),
                options,
            )
        except InvalidInputError as exc:
            problems.append(_field_of(where, exc))
            continue
        except TypeError:  # a goal setting of the wrong type that Goal's own checks did not reach
            problems.append(Problem(f"{where}.options", "has a value of the wrong type"))
            continue
        built.append(Mission(ident, job, depart, priority))
    tours = _tours(raw_tours, map_ref, trains, names, defaults, seen, len(missions), admission, problems)
    if problems or margin is None:
        raise FleetError(src, problems)
    return Fleet(src, map_name, tuple(built), margin, tours)


def _tours(
    raw: list[Any],
    map_ref: MapRef | None,
    trains: dict[str, Train],
    names: set[str],
    defaults: dict[str, Any],
    seen: set[str],
    n_missions: int,
    admission: Admission,
    problems: list[Problem],
) -> tuple[TourMission, ...]:
    """A fleet's ``tours:``, each validated as a tour file is (its errors named ``tour ID.FIELD``)."""
    if not raw:
        return ()
    from trailerplan.fleet.milkrun import tour_job_from_doc

    stations = None
    if map_ref is not None:
        try:
            stations = load_map_ref(map_ref, MapLimits()).stations
        except InvalidInputError as exc:  # said for the map already, when it was read
            problems.append(Problem("map", exc.problem))
    try:
        # A tour takes the fleet's plan options, not its goal settings: a stop's come from its station.
        goal_kw, _ = split_settings(defaults)
        plan_defaults = {k: v for k, v in defaults.items() if k not in goal_kw}
    except InvalidInputError:
        plan_defaults = {}  # each mission names the bad default
    built: list[TourMission] = []
    duplicate = "duplicate id (missions and tours share ids)"
    for i, ident, t in _entries(raw, "tours", "tour", duplicate, seen, problems):
        where = f"tour {ident}"
        extra = _unknown_keys(t, _TOUR_KEYS, where)
        if extra:
            problems.extend(extra)
            continue
        ref = t.get("train")
        if not _known_train(ref, where, trains, names, problems):
            continue
        depart = _seconds(t.get("depart_at", 0.0), f"{where}.depart_at", MAX_DEPART_S, problems)
        priority = t.get("priority", n_missions + i)
        if isinstance(priority, bool) or not isinstance(priority, int) or not -(10**6) <= priority <= 10**6:
            problems.append(
                Problem(
                    f"{where}.priority",
                    f"must be an integer in ±1000000 (lower goes first), got {shown(priority)}",
                )
            )
            continue
        own = t.get("options") or {}
        if not isinstance(own, dict):
            problems.append(Problem(f"{where}.options", "must be a mapping"))
            continue
        if depart is None or map_ref is None or stations is None:
            continue
        body = {k: v for k, v in t.items() if k not in _TOUR_OWN_KEYS}
        try:
            opts = {**plan_defaults, **own}
            # The same admission as a mission's: the server's time limits, default and maximum.
            opts["time_limit"] = admission.time_limit(opts.get("time_limit"))
            body["options"] = opts
            job = tour_job_from_doc(body, map_ref, stations, trains[ref])
        except InvalidInputError as exc:
            problems.append(_field_of(where, exc))
            continue
        built.append(TourMission(ident, job, depart, priority))
    return tuple(built)


def _seconds(value: Any, where: str, most: float, problems: list[Problem]) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0 <= value <= most:
        problems.append(Problem(where, f"must be a number of seconds in [0, {most:g}], got {shown(value)}"))
        return None
    return float(value)


# A runner plans ``(mission id, job)`` pairs and yields each outcome as it finishes, in any
# order: the local process pool, a Dask cluster, or (in the server) the server's own pool.
MissionRunner = Callable[[Sequence[tuple[str, PlanJob]]], Iterator[tuple[str, JobOutcome]]]
# The same for a fleet's tours: each one drive, planned leg after leg in one worker.
TourRunner = Callable[[Sequence[tuple[str, "TourJob"]]], Iterator[tuple[str, "TourOutcome"]]]


def atomic_write(path: Path, text: str) -> None:
    """Write a file so that a reader sees the old text or the new, never part of it.

    Each write has its own temporary file: the server writes a batch's summary
    from several threads at once (one per mission that finishes), and a name
    shared by them let one thread's rename take another's file away.
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def result_record(ident: str, digest: str, outcome: JobOutcome) -> dict[str, Any]:
    """A mission's record for :func:`mission_file`: its id, its plan or its error, and its input hash."""
    if outcome.document is not None:
        return {"id": ident, "input_hash": digest, "plan": outcome.document}
    assert outcome.error is not None  # invalid or failed: a cancelled mission has no record
    return {"id": ident, "input_hash": digest, "error": outcome.error.as_dict()}


def tour_record(ident: str, digest: str, outcome: TourOutcome) -> dict[str, Any]:
    """A tour's record, as a mission's (``plan`` is the tour's one plan document), ``kind`` ``tour``.

    A tour with no path to a stop has ``no_path`` (the stop's index and why) in place of a plan.
    """
    rec: dict[str, Any] = {"id": ident, "kind": "tour", "input_hash": digest}
    if outcome.document is not None:
        rec["plan"] = outcome.document
    elif outcome.error is not None:
        rec["error"] = outcome.error.as_dict()
    else:
        rec["no_path"] = {"failed_stop": outcome.failed_stop, "reason": outcome.reason}
    return rec


def tour_hash(job: TourJob, map_hash: str) -> str:
    """SHA-256 of everything a tour's plan depends on (a rerun keeps a tour whose hash is unchanged)."""
    from trailerplan.fleet.tours import tour_to_dict
    from trailerplan.kinematics.train import train_to_mapping

    canonical = {
        "map": map_hash,
        "train": train_to_mapping(job.train),
        "start": asdict(job.tour.start),
        "tour": tour_to_dict(job.tour),
        "options": asdict(job.options),
    }
    return hashlib.sha256(json.dumps(canonical, sort_keys=True).encode()).hexdigest()


def _solved(record: dict[str, Any]) -> bool:
    return "plan" in record and record["plan"]["status"] == "solved"


def local_runner(workers: int) -> MissionRunner:
    """Plan on a pool of ``workers`` local processes."""
    return lambda jobs: local_map(run_plan_job, jobs, workers)


def dask_runner(address: str) -> MissionRunner:
    """Plan on the Dask cluster whose scheduler is at ``address``."""
    return lambda jobs: dask_map(run_plan_job, jobs, address, "trailerplan-plan")


def local_tour_runner(workers: int) -> TourRunner:
    """Plan tours on a pool of ``workers`` local processes, one tour per worker."""
    from trailerplan.fleet.milkrun import run_tour_job

    return lambda jobs: local_map(run_tour_job, jobs, workers)


def dask_tour_runner(address: str) -> TourRunner:
    """Plan tours on the Dask cluster whose scheduler is at ``address``."""
    from trailerplan.fleet.milkrun import run_tour_job

    return lambda jobs: dask_map(run_tour_job, jobs, address, "trailerplan-tour")


def _kept(out: Path, ident: str, digest: str) -> bool:
    """Whether the folder holds this entry's record, made from the same inputs."""
    f = out / mission_file(ident)
    if not f.exists():
        return False
    try:
        kept = json.loads(f.read_text())
    except (json.JSONDecodeError, OSError):
        return False
    return bool(kept.get("id") == ident and kept.get("input_hash") == digest)


def run_batch(
    fleet: Fleet,
    out: Path,
    runner: MissionRunner | None = None,
    *,
    workers: int | None = None,
    cluster: str | None = None,
    options: BatchOptions = BatchOptions(),
    progress: Callable[[str], None] = lambda line: None,
    partial: bool = False,
    tour_runner: TourRunner | None = None,
    should_stop: Callable[[], bool] = lambda: False,
) -> dict[str, Any]:
    """Plan every mission and tour not already planned with the same inputs; write the outputs.

    The one batch loop, for ``trailerplan batch`` and ``POST /batches`` alike.

    Args:
        fleet: The validated fleet.
        out: The output folder (resumable: a mission whose inputs are unchanged is kept).
        runner: Where missions are planned (and the matrices of tours to optimise);
            default a Dask cluster at ``cluster`` if given, else ``workers`` local
            processes (one per core).
        workers: Local worker processes for the default runners.
        cluster: Dask scheduler address for the default runners.
        options: What else to write (pictures, orders) and how to schedule.
        progress: Called with a progress line after every mission and tour.
        partial: Rewrite the summary after every mission, so that it can be shown as it grows.
        tour_runner: Where tours are planned; default as ``runner``'s.
        should_stop: Asked before the tours start: once true, they stay pending.

    With ``options.vda5050`` (a version), every solved mission's order is written to
    ``out/orders/<id>.json`` too. Conflicts are in time (:mod:`.schedule`),
    with ``options.time_margin`` seconds of safety (default: the fleet's
    ``time_margin_s``); with ``options.resolve``, later missions (by priority) are
    delayed by the least that removes every conflict.

    Returns:
        The summary written to ``out/summary.json``.
    """
    if runner is None:
        runner = dask_runner(cluster) if cluster else local_runner(workers or os.cpu_count() or 1)
    if tour_runner is None:
        n = workers or os.cpu_count() or 1
        tour_runner = dask_tour_runner(cluster) if cluster else local_tour_runner(n)
    plans_dir = out / "plans"
    plans_dir.mkdir(parents=True, exist_ok=True)
    for stale in plans_dir.glob(".*.tmp"):
        stale.unlink()  # left by a process killed mid-write: never a finished plan
    # A fleet has one map: read it once, not once per mission.
    ref = fleet.map_ref
    map_hash = load_map_ref(ref, MapLimits()).content_hash if ref is not None else ""
    digests = {m.id: m.job.input_hash(map_hash) for m in fleet.missions}
    digests.update({t.id: tour_hash(t.job, map_hash) for t in fleet.tours})
    todo = [(ident, job) for ident, job in fleet.jobs if not _kept(out, ident, digests[ident])]
    tours_todo = [(t.id, t.job) for t in fleet.tours if not _kept(out, t.id, digests[t.id])]
    total = len(todo) + len(tours_todo)
    reused = len(fleet.entries) - total
    t0 = time.monotonic()
    count = {"done": 0, "solved": 0, "failed": 0}

    def finished(ident: str, record: dict[str, Any]) -> None:
        atomic_write(out / mission_file(ident), json.dumps(record))
        ok = _solved(record)
        count["done"] += 1
        count["solved"] += ok
        count["failed"] += not ok
        done = count["done"]
        rate = done / max(1e-9, time.monotonic() - t0)
        eta = (total - done) / rate if rate else 0.0
        progress(
            f"[{done}/{total}] solved {count['solved']} failed {count['failed']} "
            f"{rate:.2f}/s ETA {eta:.0f}s (kept {reused})"
        )
        if partial:
            write_outputs(fleet, out, reused, final=False)

    for ident, outcome in runner(todo):
        if outcome.status == "cancelled":
            continue  # nothing planned: no record, the mission stays pending
        finished(ident, result_record(ident, digests[ident], outcome))
    if tours_todo and not should_stop():
        ordered, reports = _order_tours(tours_todo, map_hash, runner)
        for ident, tour_outcome in tour_runner(ordered):
            if tour_outcome.status != "solved" and should_stop():
                continue  # cut short by a cancel: not planned, the tour stays pending
            if tour_outcome.status == "solved" and ident in reports and tour_outcome.document is not None:
                report = {**reports[ident], "planned_length_m": tour_outcome.document["metrics"]["length_m"]}
                tour_outcome.document["tour"]["order"] = report
            finished(ident, tour_record(ident, digests[ident], tour_outcome))
    return write_outputs(fleet, out, reused, options=options)


def _order_tours(
    tours: list[tuple[str, TourJob]], map_hash: str, runner: MissionRunner
) -> tuple[list[tuple[str, TourJob]], dict[str, dict[str, Any]]]:
    """Each ``order: optimise`` tour in its best order by the matrix (planned on ``runner``)."""
    from trailerplan.fleet.milkrun import order_tour

    out, reports = [], {}
    for ident, job in tours:
        if job.tour.order == "optimise":
            job, reports[ident] = order_tour(job, map_hash, runner)
        out.append((ident, job))
    return out, reports


def write_outputs(
    fleet: Fleet,
    out: Path,
    reused: int = 0,
    *,
    final: bool = True,
    options: BatchOptions = BatchOptions(),
) -> dict[str, Any]:
    """Write the summary, CSV and footprints (and, when ``final``, the report, pictures and orders).

    Missions whose record is not written yet count as ``pending``, so the
    server can call this after every mission and show the summary as it grows.
    """
    records = []
    for entry in fleet.entries:
        f = out / mission_file(entry.id)
        records.append(json.loads(f.read_text()) if f.exists() else {"id": entry.id, "pending": True})
    overlaps = mission_conflicts(records)
    margin = fleet.time_margin_s if options.time_margin is None else options.time_margin
    schedule = _schedule(fleet, records, margin, options.resolve)
    summary = _summarise(fleet, records, reused, overlaps, schedule)
    atomic_write(out / "summary.json", json.dumps(summary, indent=1))
    atomic_write(out / "summary.csv", _csv(summary["missions"]))
    atomic_write(out / "footprints.geojson", json.dumps(_footprints(records)))
    if not final:
        return summary
    ref = fleet.map_ref
    grid_map = load_map_ref(ref, MapLimits()) if ref is not None else None
    if grid_map is not None:
        from trailerplan.render.report import batch_report

        atomic_write(out / "report.html", batch_report(grid_map, summary, records, overlaps))
    if options.png and grid_map is not None:
        _pictures(grid_map, records, overlaps, out)
    if options.vda5050:
        _orders(records, out / "orders", options.vda5050)
    return summary


def _orders(records: list[dict[str, Any]], orders_dir: Path, version: str) -> None:
    from trailerplan.vda5050.orders import order_from_plan

    orders_dir.mkdir(parents=True, exist_ok=True)
    for rec in records:
        if _solved(rec):
            order = order_from_plan(rec["plan"], version, order_id=rec["id"])
            atomic_write(orders_dir / Path(mission_file(rec["id"])).name, json.dumps(order))


def mission_conflicts(records: list[dict[str, Any]]) -> list[tuple[str, str, Any]]:
    """``(a, b, overlap)`` for every pair of missions whose whole-train footprints overlap.

    ``overlap`` is the shapely intersection (area over 1e-6 m²), in fleet order.
    """
    import shapely
    import shapely.geometry

    shapes = []
    for rec in records:
        train = union_feature(rec.get("plan", {}))
        if train is not None:
            shapes.append((rec["id"], shapely.geometry.shape(train["geometry"])))
    out: list[tuple[str, str, Any]] = []
    if not shapes:
        return out
    geoms = [g for _, g in shapes]
    tree = shapely.STRtree(geoms)
    a, b = tree.query(geoms, predicate="intersects")
    for i, j in sorted(zip(a.tolist(), b.tolist(), strict=True)):
        if i < j:
            overlap = shapely.intersection(geoms[i], geoms[j])
            if overlap.area > 1e-6:
                out.append((shapes[i][0], shapes[j][0], overlap))
    return out


def _schedule(fleet: Fleet, records: list[dict[str, Any]], margin: float, resolve: bool) -> dict[str, Any]:
    """Departures, conflicts in time and (with ``resolve``) the delays that remove them."""
    from trailerplan.fleet.schedule import occupancy, time_conflicts
    from trailerplan.fleet.schedule import resolve as least_delays

    entries = fleet.entries
    wanted = [m.depart_at for m in entries]
    occupied = [
        (k, occupancy(rec["id"], rec["plan"]))
        for k, rec in enumerate(records)
        if _solved(rec) and rec["plan"].get("t")
    ]
    departures = list(wanted)
    if resolve and occupied:
        priority = [entries[k].priority for k, _ in occupied]
        order = sorted(range(len(occupied)), key=lambda i: (priority[i], occupied[i][0]))
        moved = least_delays([(occ, wanted[k]) for k, occ in occupied], order, margin)
        for (k, _), d in zip(occupied, moved, strict=True):
            departures[k] = d
    conflicts = time_conflicts([(occ, departures[k]) for k, occ in occupied], margin)
    duration = {k: occ.duration for k, occ in occupied}
    return {
        "time_margin_s": margin,
        "resolved": resolve,
        "depart_at": departures,
        "delay_s": [round(d - w, 3) for d, w in zip(departures, wanted, strict=True)],
        "arrive_at": [
            round(departures[k] + duration[k], 3) if k in duration else None for k in range(len(records))
        ],
        "conflicts": [
            {
                "missions": list(c.missions),
                "place": list(c.place),
                "overlap_m2": c.overlap_m2,
                "window_s": list(c.window),
            }
            for c in conflicts
        ],
    }


def _summarise(
    fleet: Fleet,
    records: list[dict[str, Any]],
    reused: int,
    overlaps: list[tuple[str, str, Any]],
    schedule: dict[str, Any],
) -> dict[str, Any]:
    rows = []
    for k, rec in enumerate(records):
        row: dict[str, Any] = {
            "id": rec["id"],
            "kind": rec.get("kind", "mission"),
            "file": mission_file(rec["id"]),
            "depart_at": round(schedule["depart_at"][k], 3),
            "delay_s": schedule["delay_s"][k],
            "arrive_at": schedule["arrive_at"][k],
        }
        unplanned = {"planning_time_s": None, "length_m": None, "duration_s": None, "corridor_width_m": None}
        if rec.get("pending"):
            row.update(unplanned, status="pending", error="")
        elif "plan" in rec:
            p = rec["plan"]
            m = p["metrics"]
            row.update(
                status=p["status"],
                planning_time_s=m.get("planning_time_s"),
                length_m=m.get("length_m"),
                duration_s=m.get("duration_s"),
                corridor_width_m=m.get("corridor_width_m"),
                error=p.get("reason", ""),
            )
        elif "no_path" in rec:  # a tour with no path to one of its stops
            row.update(unplanned, status="no_path", error=rec["no_path"]["reason"])
        else:
            row.update(unplanned, status="error", error=rec["error"]["message"])
        rows.append(row)
    shared = []
    for a, b, overlap in overlaps:
        c = overlap.centroid
        shared.append(
            {
                "missions": [a, b],
                "overlap_m2": round(float(overlap.area), 4),
                "place": [round(float(c.x), 3), round(float(c.y), 3)],
            }
        )
    counts = {s: sum(r["status"] == s for r in rows) for s in ("solved", "no_path", "error")}
    if any(r["status"] == "pending" for r in rows):
        counts["pending"] = sum(r["status"] == "pending" for r in rows)
    return {
        "fleet": fleet.source,
        "map": fleet.map_name,
        "missions": rows,
        "counts": counts,
        "kept_from_earlier_run": reused,
        "time_margin_s": schedule["time_margin_s"],
        "resolved": schedule["resolved"],
        "conflicts": schedule["conflicts"],
        "shared_floor": shared,
    }


def _csv(rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(
        buf,
        [
            "id",
            "status",
            "depart_at",
            "delay_s",
            "arrive_at",
            "planning_time_s",
            "length_m",
            "duration_s",
            "corridor_width_m",
            "error",
            "file",
        ],
        extrasaction="ignore",  # the kind is in summary.json; the CSV keeps its columns
    )
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _footprints(records: list[dict[str, Any]]) -> dict[str, Any]:
    feats = []
    for rec in records:
        f = union_feature(rec.get("plan", {}))
        if f is not None:
            props = {"mission": rec["id"], "frame": "map", "units": "m"}
            feats.append({"type": "Feature", "properties": props, "geometry": f["geometry"]})
    return {"type": "FeatureCollection", "coordinate_system": COORDINATE_SYSTEM, "features": feats}


def _pictures(
    grid_map: Any,
    records: list[dict[str, Any]],
    overlaps: list[tuple[str, str, Any]],
    out: Path,
) -> None:
    from trailerplan.planner.document import plan_from_dict
    from trailerplan.render.plot import render_corridors, render_plan

    plans = []
    for rec in records:
        ident = rec["id"]
        if "plan" not in rec:
            continue
        plan = plan_from_dict(rec["plan"])
        render_plan(grid_map, plan, (out / mission_file(ident)).with_suffix(".png"), title=ident)
        if plan.status == "solved":
            plans.append((ident, plan))
    render_corridors(grid_map, plans, out / "corridors.png", overlaps)


def print_progress(line: str) -> None:
    """A progress line on stderr, rewritten in place on a terminal."""
    end = "\r" if sys.stderr.isatty() else "\n"
    sys.stderr.write(line + end)
    sys.stderr.flush()
