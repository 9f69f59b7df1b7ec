"""The ``trailerplan`` command line.

Exit codes (:func:`trailerplan.errors.exit_code` maps errors to them):

- 0: success (``batch``: every mission solved);
- 1: no path within the limit (``plan``), or at least one mission of a
  ``batch`` got ``no_path`` or an error (``summary.json`` says which);
- 2: invalid input, an invalid fleet file, or an output path that cannot be
  written, with one line on stderr naming the file, field and problem. Output
  paths are checked before any planning starts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidInputError, InvalidRequestError, PlanningError, exit_code
from trailerplan.planner.problem import (
    DEFAULT_GOAL_TOLERANCE_XY,
    DEFAULT_GOAL_TOLERANCE_YAW,
    PLANNERS,
    SETTINGS,
)

__all__ = ["main", "parse_pose"]

# Options whose values may start with '-' (negative warehouse coordinates).
_POSE_OPTIONS = ("--start", "--goal", "--goal-tolerance", "--start-trailers")


def _version() -> str:
    from trailerplan import __version__

    return __version__


def check_output_file(path: str | None, flag: str) -> None:
    """Refuse, before any work, an output file that cannot be written.

    Raises:
        InvalidRequestError: naming the flag and the path.
    """
    if not path:
        return
    target = Path(path)
    if target.is_dir():
        raise InvalidRequestError(f"{path} is a directory, not a file", field=flag)
    parent = target.parent
    if not parent.is_dir():
        raise InvalidRequestError(f"cannot write {path}: folder {parent} does not exist", field=flag)
    _probe(parent, path, flag)


def check_output_dir(path: str, flag: str) -> None:
    """Create an output folder (and its parents) now, or refuse it before any work."""
    target = Path(path)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InvalidRequestError(f"cannot create folder {path} ({exc.strerror})", field=flag) from None
    _probe(target, path, flag)


def _probe(folder: Path, path: str, flag: str) -> None:
    # Writing a file is the only test that holds for root, read-only mounts and ACLs alike.
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".trailerplan-probe-"):
            pass
    except OSError as exc:
        raise InvalidRequestError(f"cannot write {path} ({exc.strerror})", field=flag) from None


def parse_pose(text: str, field: str, n: int | None = 3) -> tuple[float, ...]:
    """Parse ``X,Y,YAW`` (metres, radians), or ``n`` comma-separated numbers (any count for ``None``).

    Raises:
        InvalidRequestError: wrong count or a value that is not a finite number.
    """
    parts = text.split(",")
    if n is not None and len(parts) != n:
        raise InvalidRequestError(f"expected {n} comma-separated numbers, got {text!r}", field=field)
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise InvalidRequestError(f"expected numbers, got {text!r}", field=field) from None
    if not all(math.isfinite(v) for v in values):
        raise InvalidRequestError(f"values must be finite, got {text!r}", field=field)
    return values


def _join_pose_values(argv: Sequence[str]) -> list[str]:
    out: list[str] = []
    it = iter(argv)
    for arg in it:
        if arg in _POSE_OPTIONS:
            value = next(it, None)
            out.append(arg if value is None else f"{arg}={value}")
        else:
            out.append(arg)
    return out


def _write_json(doc: Any, out: str | None) -> None:
    text = json.dumps(doc, indent=None if out else 2, allow_nan=False)
    if out:
        _atomic_write(Path(out), text + "\n")
    else:
        sys.stdout.write(text + "\n")


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InvalidRequestError(f"cannot write ({exc.strerror})", source=str(path)) from None


def _cmd_analyze(args: argparse.Namespace) -> int:
    from trailerplan.kinematics.analysis import steady_state
    from trailerplan.kinematics.train import load_train

    train = load_train(args.train)
    states = steady_state(train, args.radius)
    doc = {
        "radius_m": args.radius,
        "trailers": [
            {
                "hitch_angle_rad": round(s.hitch_angle, 9),
                "radius_m": round(s.radius, 9),
                "offtracking_m": round(s.offtracking, 9),
                "stable": s.stable,
                "equilibria": [
                    {"hitch_angle_rad": round(e.hitch_angle, 9), "stable": e.stable} for e in s.equilibria
                ],
            }
            for s in states
        ],
    }
    _write_json(doc, None)
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    from trailerplan.kinematics.train import load_train
    from trailerplan.planner.simulate import load_reference, simulate

    check_output_file(args.out, "--out")
    check_output_file(args.png, "--png")
    train = load_train(args.train)
    reference = load_reference(args.reference)
    result = simulate(train, reference)
    if args.png:
        from trailerplan.render.plot import render_simulation

        render_simulation(result.poses, train, args.png)
    _write_json(result.to_dict(), args.out)
    return 0


def _cmd_maps_list(args: argparse.Namespace) -> int:
    from trailerplan.maps.bundled import BUNDLED, load_map
    from trailerplan.maps.summary import map_summary

    _write_json({"maps": [map_summary(load_map(b.name)) for b in BUNDLED]}, None)
    return 0


def _cmd_maps_info(args: argparse.Namespace) -> int:
    from trailerplan.maps.bundled import load_map
    from trailerplan.maps.geometry import build_geometry
    from trailerplan.maps.summary import map_summary

    m = load_map(args.map)
    _write_json(map_summary(m, build_geometry(m)), None)
    return 0


def _cmd_maps_render(args: argparse.Namespace) -> int:
    from trailerplan.maps.bundled import load_map
    from trailerplan.render.plot import render_map

    check_output_file(args.out, "--out")
    m = load_map(args.map)
    render_map(m, args.out, title=m.name)
    _write_json({"map": m.name, "png": args.out}, None)
    return 0


def _cmd_maps_stations(args: argparse.Namespace) -> int:
    from trailerplan.maps.bundled import load_map
    from trailerplan.maps.stations import stations_to_list

    m = load_map(args.map)
    _write_json({"map": m.name, "stations": stations_to_list(m.stations)}, None)
    return 0


def _check_workers(workers: int | None) -> None:
    """``--workers``, if given, within 1..256."""
    if workers is not None and not 1 <= workers <= 256:
        raise InvalidRequestError(f"must lie in 1..256, got {workers}", field="--workers")


def _pool_flags(p: argparse.ArgumentParser, what: str = "") -> None:
    """``--workers`` and ``--cluster``: where the work runs (``what`` names it, if not the command's own)."""
    for_what = f" for {what}" if what else ""
    p.add_argument("--workers", type=int, help=f"local worker processes{for_what} (default: one per core)")
    p.add_argument("--cluster", help=f"Dask scheduler address{for_what}, e.g. tcp://127.0.0.1:8786")


def _runner(workers: int | None, cluster: str | None) -> Any:
    from trailerplan.fleet.batch import dask_runner, local_runner

    _check_workers(workers)
    return dask_runner(cluster) if cluster else local_runner(workers or os.cpu_count() or 1)


def _matrix_cache(folder: str | None) -> Any:
    from trailerplan.fleet.matrix import MatrixCache

    if folder is None:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        folder = str(Path(base) / "trailerplan" / "matrix")
    check_output_dir(folder, "--cache-dir")
    return MatrixCache(Path(folder))


def _cmd_tour(args: argparse.Namespace) -> int:
    from trailerplan.fleet.milkrun import load_tour_file, order_tour, run_tour_job

    check_output_dir(args.out, "--out")
    job, grid_map = load_tour_file(args.tour)
    report = None
    if job.tour.order == "optimise":
        job, report = order_tour(
            job, grid_map.content_hash, _runner(args.workers, args.cluster), _matrix_cache(args.cache_dir)
        )
    outcome = run_tour_job(job)
    if outcome.error is not None:
        raise InvalidRequestError(outcome.error.problem, field=outcome.error.field, source=args.tour)
    if outcome.document is None:
        print(f"trailerplan tour: no path: {outcome.reason}", file=sys.stderr)
        return 1
    doc = outcome.document
    if report is not None:
        report["planned_length_m"] = doc["metrics"]["length_m"]
        doc["tour"]["order"] = report
    _write_json(doc, str(Path(args.out) / "tour.json"))
    summary = {
        "status": doc["status"],
        "length_m": doc["metrics"]["length_m"],
        "duration_s": doc["metrics"]["duration_s"],
        "stops": [
            {k: st[k] for k in ("station", "vehicle", "arrive_s", "depart_s", "align_error_m")}
            for st in doc["tour"]["stops"]
        ],
        "order": report,
        "out": str(Path(args.out) / "tour.json"),
    }
    _write_json(summary, None)
    return 0


def _cmd_matrix(args: argparse.Namespace) -> int:
    from trailerplan.fleet.matrix import compute_matrix, station_points
    from trailerplan.kinematics.train import load_train
    from trailerplan.maps.bundled import BUNDLED, load_map, route_graph_path
    from trailerplan.maps.refs import BundledMap, MapFile
    from trailerplan.maps.stations import find_station, stations_from_route_graph
    from trailerplan.planner.problem import PlanOptions

    check_output_file(args.out, "--out")
    grid_map = load_map(args.map)
    ref = (
        BundledMap(args.map)
        if any(b.name == args.map for b in BUNDLED)
        else MapFile(str(Path(args.map).resolve()))
    )
    train = load_train(args.train)
    stations = grid_map.stations
    if args.route_graph_nodes:
        graph = route_graph_path(args.map) if args.map in {b.name for b in BUNDLED} else None
        if graph is None:
            raise InvalidRequestError("the map has no bundled route graph", field="--route-graph-nodes")
        ids = [int(v) for v in parse_pose(args.route_graph_nodes, "--route-graph-nodes", None)]
        stations = stations_from_route_graph(json.loads(graph.read_text()), str(graph), ids)
    if args.stations:
        stations = tuple(find_station(stations, n, "--stations") for n in args.stations.split(","))
    align = 0 if args.align == "tractor" else int(args.align)
    points = station_points(train, stations, align)
    options = PlanOptions(seed=args.seed, time_limit=args.time_limit, restarts=args.restarts)

    def progress(done: int, total: int) -> None:
        if done == total or done % 10 == 0:
            print(f"matrix: {done}/{total} pairs", file=sys.stderr)

    matrix = compute_matrix(
        ref,
        grid_map.content_hash,
        train,
        points,
        options,
        _runner(args.workers, args.cluster),
        cache=None if args.no_cache else _matrix_cache(args.cache_dir),
        progress=progress,
    )
    if args.format == "csv":
        text = matrix.to_csv()
        if args.out:
            _atomic_write(Path(args.out), text)
        else:
            sys.stdout.write(text)
    else:
        _write_json(matrix.to_dict(), args.out)
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    from trailerplan.kinematics.train import load_train
    from trailerplan.maps.bundled import load_map
    from trailerplan.planner.document import plan_to_dict
    from trailerplan.planner.plan import plan
    from trailerplan.planner.problem import Goal, Start, split_settings

    check_output_file(args.out, "--out")
    check_output_file(args.png, "--png")
    check_output_file(args.speed_png, "--speed-png")
    start = parse_pose(args.start, "--start")
    goal = parse_pose(args.goal, "--goal")
    settings = _settings(args)
    trailer_yaws = None
    if args.start_trailers:
        trailer_yaws = parse_pose(args.start_trailers, "--start-trailers", n=None)
    train = load_train(args.train)
    grid_map = _with_rules(load_map(args.map), args)
    try:
        goal_kw, options = split_settings(settings)
    except InvalidInputError as exc:
        raise InvalidRequestError(exc.problem, field=_flag_for(exc.field)) from None
    try:
        start_v = Start(start[0], start[1], start[2], trailer_yaws)
    except InvalidInputError as exc:
        flag = "--start-trailers" if "trailer_yaws" in (exc.field or "") else "--start"
        raise InvalidRequestError(exc.problem, field=flag) from None
    try:
        goal_v = Goal(goal[0], goal[1], goal[2], **goal_kw)
    except InvalidInputError as exc:
        goal_flag = "--goal" if exc.field in ("goal.x", "goal.y", "goal.yaw") else _flag_for(exc.field)
        raise InvalidRequestError(exc.problem, field=goal_flag) from None
    try:
        result = plan(grid_map, train, start_v, goal_v, options)
    except InvalidInputError as exc:
        if exc.field == "start.trailer_yaws":
            raise InvalidRequestError(exc.problem, field="--start-trailers") from None
        raise
    if args.png:
        from trailerplan.render.plot import render_plan

        render_plan(grid_map, result, args.png)
    if args.speed_png and result.solved:
        from trailerplan.render.plot import render_speed

        render_speed(result, args.speed_png)
    doc = plan_to_dict(result)
    if args.out:
        _write_json(doc, args.out)
        summary = {"status": result.status, "out": args.out, **result.metrics}
        for key in ("reason", "explanation", "largest_feasible_clearance_m", "narrowest"):
            if key in doc:
                summary[key] = doc[key]
        sys.stdout.write(json.dumps(summary) + "\n")
    else:
        _write_json(doc, None)
    return 0 if result.solved else 1


def _service_settings(overrides: dict[str, Any]) -> Any:
    """The service's settings from the environment and these flags; a bad one is exit 2, named."""
    from pydantic import ValidationError

    from trailerplan.service.settings import Settings

    try:
        return Settings(**overrides)
    except ValidationError as exc:
        first = exc.errors()[0]
        name = ".".join(str(p) for p in first.get("loc", ())) or "settings"
        message = str(first.get("msg", "invalid"))
        raise InvalidRequestError(message, field=f"TRAILERPLAN_{name.upper()}") from None


def _store_of(settings: Any) -> Any:
    """Open (and migrate) the settings' store; one that cannot be opened is exit 2, named, not a traceback."""
    from trailerplan.service.storage import open_store

    return open_store(
        settings.database(),
        settings.data_dir,
        "TRAILERPLAN_DATABASE_URL" if settings.database_url else "--data-dir",
    )


def _open_store(args: argparse.Namespace) -> Any:
    """The store ``serve`` would open with the same environment and ``--data-dir``/``--database-url``."""
    overrides = {
        k: v for k, v in (("data_dir", args.data_dir), ("database_url", args.database_url)) if v is not None
    }
    return _store_of(_service_settings(overrides))


def _cmd_db_export(args: argparse.Namespace) -> int:
    from trailerplan.service.backup import export_store

    out = Path(args.file)
    # Written beside and renamed: a failed export never leaves half a backup under the name.
    part = out.with_name(out.name + ".part")
    store = _open_store(args)
    try:
        try:
            f = part.open("w", encoding="utf-8")
        except OSError as exc:
            raise InvalidRequestError(
                f"cannot be written ({exc.strerror})", field="FILE", source=str(out)
            ) from None
        with f:
            counts = export_store(store, f)
        part.replace(out)
    finally:
        store.close()
        part.unlink(missing_ok=True)
    sys.stdout.write(json.dumps({"file": str(out), "rows": counts}) + "\n")
    return 0


def _cmd_db_import(args: argparse.Namespace) -> int:
    from trailerplan.service.backup import import_store, read_lines

    try:
        f = open(args.file, encoding="utf-8")  # noqa: SIM115 - closed below, after the store
    except OSError as exc:
        raise InvalidRequestError(
            f"cannot be read ({exc.strerror})", field="FILE", source=args.file
        ) from None
    store = _open_store(args)
    try:
        with f:
            counts = import_store(store, read_lines(f), source=args.file)
    except UnicodeDecodeError:
        raise InvalidRequestError("is not UTF-8 text", source=args.file) from None
    finally:
        store.close()
    rows = {name: {"added": a, "kept": k} for name, (a, k) in counts.items()}
    sys.stdout.write(json.dumps({"file": args.file, "rows": rows}) + "\n")
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    import logging

    overrides: dict[str, Any] = {
        k: v
        for k, v in (
            ("host", args.host),
            ("port", args.port),
            ("data_dir", args.data_dir),
            ("database_url", args.database_url),
            ("workers", args.workers),
            ("allow_unauthenticated", True if args.insecure_no_key else None),
        )
        if v is not None
    }
    settings = _service_settings(overrides)
    # Before anything starts: without a key, any web page could write here.
    exposure = settings.unprotected_exposure()
    if exposure is not None:
        raise InvalidRequestError(exposure, field="--host")
    # A database that cannot be opened is one line, and its migrations run here, not inside the
    # server's start-up (where a failure is a traceback).
    _store_of(settings).close()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    return _serve(settings)


# Past the grace period, how long uvicorn waits for the cut plans' answers before it drops
# their connections (s): a cancelled plan's worker lets go within about 50 ms.
_ANSWER_S = 5


def _serve(settings: Any) -> int:
    """Serve until SIGTERM or Ctrl-C, then drain: the exit code (0 after a drained stop).

    On the signal uvicorn closes the listening socket (a new connection is
    refused, and a load balancer tries another replica), closes idle
    connections, and waits for the requests it has. The runtime gives them, and
    the jobs and batches running, ``shutdown_grace_s``; what still runs then is
    cancelled (a plan held open answers 503 with ``Retry-After``, a job or batch
    ends ``interrupted``), then the workers stop and the process exits.
    """
    import math
    import signal

    import uvicorn

    from trailerplan.service.app import create_app

    app = create_app(settings)

    class _Server(uvicorn.Server):
        def handle_exit(self, sig: int, frame: Any) -> None:
            # Called by the signal; the drain itself runs on the event loop.
            runtime = getattr(app.state, "runtime", None)
            if runtime is not None:
                runtime.request_drain()
            super().handle_exit(sig, frame)

    config = uvicorn.Config(
        app,
        host=settings.host,
        port=settings.port,
        log_level="info",
        timeout_graceful_shutdown=math.ceil(settings.shutdown_grace_s) + _ANSWER_S,
    )
    # Uvicorn raises the signal again once it has shut down, to the handler found before it:
    # SIGTERM's default would end a cleanly drained server with -15 instead of 0.
    signal.signal(signal.SIGTERM, lambda *_: None)
    _Server(config).run()
    return 0


def _cmd_batch(args: argparse.Namespace) -> int:
    from trailerplan.fleet.batch import (
        MAX_TIME_MARGIN_S,
        BatchOptions,
        FleetError,
        load_fleet,
        print_progress,
        run_batch,
    )

    _check_workers(args.workers)
    try:
        fleet = load_fleet(args.fleet)
    except FleetError as exc:
        for problem in exc.problems:
            print(f"trailerplan batch: error: {args.fleet}: {problem}", file=sys.stderr)
        return 2
    if args.time_margin is not None and not 0 <= args.time_margin <= MAX_TIME_MARGIN_S:
        raise InvalidRequestError(
            f"must lie in [0, {MAX_TIME_MARGIN_S:g}] s, got {args.time_margin}", field="--time-margin"
        )
    check_output_dir(args.out, "--out")
    options = BatchOptions(
        png=args.png, vda5050=args.vda5050, resolve=args.resolve, time_margin=args.time_margin
    )
    out = Path(args.out)
    summary = run_batch(
        fleet, out, workers=args.workers, cluster=args.cluster, options=options, progress=print_progress
    )
    shown = {k: summary[k] for k in ("counts", "kept_from_earlier_run", "conflicts")}
    if args.resolve:
        shown["delays_s"] = {r["id"]: r["delay_s"] for r in summary["missions"] if r["delay_s"]}
    _write_json(shown, None)
    failed = [r["id"] for r in summary["missions"] if r["status"] != "solved"]
    if failed:
        print(
            f"trailerplan batch: {len(failed)} mission(s) not solved: {', '.join(failed)} (see summary.json)",
            file=sys.stderr,
        )
        return 1
    return 0


def _audit_map_ref(name: str) -> Any:
    """A bundled map by name, else a map file (its path made absolute for the workers)."""
    from trailerplan.maps.bundled import BUNDLED
    from trailerplan.maps.refs import BundledMap, MapFile

    if any(b.name == name for b in BUNDLED):
        return BundledMap(name)
    return MapFile(str(Path(name).resolve()))


def _cmd_audit(args: argparse.Namespace) -> int:
    from trailerplan.fleet.audit import AuditOptions, run_audit, write_audit
    from trailerplan.kinematics.train import load_train
    from trailerplan.maps.bundled import load_map, route_graph_path
    from trailerplan.maps.routegraph import load_route_graph

    _check_workers(args.workers)
    flags = {"clearance_m": "--clearance", "fallback_time_s": "--fallback-time", "seed": "--seed"}
    try:
        options = AuditOptions(
            clearance_m=args.clearance,
            fallback_time_s=args.fallback_time
            if args.fallback_time is not None
            else (0.0 if args.vary else 2.0),
            seed=args.seed,
            reversals=args.reversals,
        )
    except InvalidRequestError as exc:
        raise InvalidRequestError(exc.problem, field=flags.get(exc.field or "", exc.field)) from None
    vary = None
    if args.vary:
        from trailerplan.fleet.sweep import parse_vary

        vary = parse_vary(args.vary)
    train = load_train(args.train)
    grid_map = load_map(args.map)
    graph_path = args.graph or route_graph_path(args.map)
    if graph_path is None:
        raise InvalidRequestError(f"{args.map} ships no route graph: give one", field="--graph")
    graph = load_route_graph(graph_path)
    check_output_dir(args.out, "--out")
    out = Path(args.out)
    map_ref = _audit_map_ref(args.map)
    if vary is not None:
        from trailerplan.fleet.batch import print_progress
        from trailerplan.fleet.sweep import run_sweep, vary_train, write_sweep

        for value in vary.values():  # every variant is a valid train, before any audit runs
            try:
                vary_train(train, vary, value)
            except InvalidInputError as exc:
                raise InvalidRequestError(f"{vary.key}={value:g}: {exc}", field="--vary") from None
        sweep = run_sweep(
            map_ref,
            train,
            graph,
            vary,
            options,
            workers=args.workers,
            cluster=args.cluster,
            progress=print_progress,
        )
        doc = write_sweep(sweep, out)
        _write_json({"sweep": doc["label"], "tightest_turn": doc["tightest_turn"], "rows": doc["rows"]}, None)
        return 0

    def progress(done: int, total: int) -> None:
        if done == total or done % 25 == 0:
            end = "\r" if sys.stderr.isatty() else "\n"
            sys.stderr.write(f"[{done}/{total}] moves checked{end}")
            sys.stderr.flush()

    audit = run_audit(
        map_ref, train, graph, options, workers=args.workers, cluster=args.cluster, progress=progress
    )
    doc = write_audit(audit, out, grid_map, png=args.png)
    summary = {k: v for k, v in doc["summary"].items() if k != "failures"}
    summary["failures"] = len(doc["summary"]["failures"])
    summary["out"] = str(out)
    _write_json(summary, None)
    if doc["summary"]["failures"]:
        print(
            f"trailerplan audit: {summary['failures']} of {summary['moves']} moves not drivable as drawn "
            f"(see {out / 'report.html'})",
            file=sys.stderr,
        )
        return 1
    return 0


def _cmd_export_vda5050(args: argparse.Namespace) -> int:
    from trailerplan.planner.document import read_plan_file
    from trailerplan.vda5050.orders import order_from_plan

    check_output_file(args.out, "--out")
    path = Path(args.plan)
    doc = read_plan_file(path)
    try:
        order = order_from_plan(doc, args.version, args.manufacturer, args.serial, args.order_id)
    except InvalidInputError as exc:
        raise InvalidRequestError(exc.problem, field=exc.field, source=str(path)) from None
    _write_json(order, args.out)
    return 0


def _cmd_export_factsheet(args: argparse.Namespace) -> int:
    from trailerplan.kinematics.train import load_train
    from trailerplan.vda5050.orders import factsheet

    check_output_file(args.out, "--out")
    for name in ("speed_max", "acceleration_max", "deceleration_max", "height_max", "max_load_mass"):
        value = getattr(args, name)
        if not math.isfinite(value) or value <= 0:
            raise InvalidRequestError("must be a positive number", field="--" + name.replace("_", "-"))
    sheet = factsheet(
        load_train(args.train),
        args.version,
        args.manufacturer,
        args.serial,
        args.speed_max,
        args.acceleration_max,
        args.deceleration_max,
        args.height_max,
        args.max_load_mass,
    )
    _write_json(sheet, args.out)
    return 0


def _cmd_completion(args: argparse.Namespace) -> int:
    import shtab

    sys.stdout.write(shtab.complete(_build_parser(), shell=args.shell) + "\n")
    return 0


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Shows every default in ``--help``, but not the noise of ``None`` and ``False``."""

    def _get_help_string(self, action: argparse.Action) -> str:
        # `is`, not `in`: 0.0 == False, and a margin of 0 m is a default worth showing.
        switch = action.nargs == 0  # a store_true/store_false flag: its default says nothing
        if switch or action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return action.help or ""
        return super()._get_help_string(action) or ""


def _with_rules(grid_map: Any, args: argparse.Namespace) -> Any:
    """The map with the traffic rules the flags give: a zone overlay and Nav2 filter masks."""
    from trailerplan._parse import parse_text, read_bytes
    from trailerplan.errors import InvalidMapError
    from trailerplan.maps import zones

    if args.zones:
        doc = parse_text(read_bytes(args.zones, InvalidMapError), "json", InvalidMapError, source=args.zones)
        grid_map = zones.with_overlay(grid_map, doc, source=args.zones)
    if args.speed_mask:
        kind, base, mult = parse_pose(args.speed_filter, "--speed-filter")
        if kind not in (1, 2):
            raise InvalidRequestError("type must be 1 (percent) or 2 (m/s)", field="--speed-filter")
        grid_map = zones.with_speed_mask(grid_map, args.speed_mask, int(kind), base, mult)
    if args.keepout_mask:
        grid_map = zones.with_keepout_mask(grid_map, args.keepout_mask)
    return grid_map


def _setting_flags(p: argparse.ArgumentParser) -> None:
    """A flag for every settable option in the table (:data:`SETTINGS`) that has one."""
    for s in SETTINGS:
        if s.flag is None:
            continue
        dest = f"setting_{s.name}"
        if isinstance(s.default, bool):
            action = "store_false" if s.inverted else "store_true"
            p.add_argument(s.flag, dest=dest, action=action, default=s.default, help=s.help)
        elif s.name == "planner":
            p.add_argument(s.flag, dest=dest, default=s.default, choices=PLANNERS, help=s.help)
        else:
            kind = int if isinstance(s.default, int) else float
            metavar = "N" if kind is int else "X"
            p.add_argument(s.flag, dest=dest, type=kind, default=s.default, metavar=metavar, help=s.help)


def _settings(args: argparse.Namespace) -> dict[str, Any]:
    """The settings the flags gave, by option name (the two goal tolerances from ``--goal-tolerance``)."""
    values = {s.name: getattr(args, f"setting_{s.name}") for s in SETTINGS if s.flag is not None}
    tol = parse_pose(args.goal_tolerance, "--goal-tolerance", n=2)
    return {**values, "tolerance_xy": tol[0], "tolerance_yaw": tol[1]}


def _flag_for(field: str | None) -> str | None:
    """The CLI flag behind a domain error's field (``options.seed`` -> ``--seed``)."""
    name = (field or "").rpartition(".")[2]
    for s in SETTINGS:
        if s.name == name:
            return s.flag or "--goal-tolerance"
    return None


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="trailerplan",
        description="Path planning for tugger trains with passive trailers. "
        "Poses are X,Y,YAW in metres and radians.",
        epilog="Exit codes: 0 success, 1 no path (or a batch mission not solved), 2 invalid input.",
        formatter_class=_Formatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, help_: str) -> argparse.ArgumentParser:
        return sub.add_parser(name, help=help_, description=help_, formatter_class=_Formatter)

    p = command("analyze", "steady state of a train on a circle")
    p.add_argument("--train", required=True, help="train spec (YAML or JSON)")
    p.add_argument("--radius", required=True, type=float, help="tractor path radius (m)")
    p.set_defaults(func=_cmd_analyze)

    p = command("simulate", "drive a train along a line/arc reference")
    p.add_argument("--train", required=True, help="train spec (YAML or JSON)")
    p.add_argument("--reference", required=True, help='JSON {"segments": [...]}')
    p.add_argument("--out", help="write the JSON here instead of stdout")
    p.add_argument("--png", help="draw the simulation to this PNG")
    p.set_defaults(func=_cmd_simulate)

    p = command("plan", "plan a path for a train on a map")
    p.add_argument("--map", required=True, help="a bundled map name or a .yaml/.geojson path")
    p.add_argument(
        "--zones", metavar="GEOJSON", help="traffic rules over the map (one_way, speed_limit, keepout)"
    )
    p.add_argument("--speed-mask", metavar="YAML", help="a Nav2 speed filter mask (map_server YAML)")
    p.add_argument(
        "--speed-filter",
        metavar="TYPE,BASE,MULT",
        default="2,0,0.01",
        help="the speed mask's filter_info: type 1 (percent) or 2 (m/s), base, multiplier",
    )
    p.add_argument("--keepout-mask", metavar="YAML", help="a Nav2 keepout filter mask (map_server YAML)")
    p.add_argument("--train", required=True, help="train spec (YAML or JSON)")
    p.add_argument("--start", required=True, help="tractor start X,Y,YAW (m, m, rad)")
    p.add_argument(
        "--start-trailers", help="start headings Y1,Y2,... of trailers 1..N (rad; default: straight behind)"
    )
    p.add_argument("--goal", required=True, help="tractor goal X,Y,YAW (m, m, rad)")
    p.add_argument(
        "--goal-tolerance",
        default=f"{DEFAULT_GOAL_TOLERANCE_XY},{DEFAULT_GOAL_TOLERANCE_YAW}",
        help="XY,YAW goal tolerance (m, rad)",
    )
    _setting_flags(p)
    p.add_argument("--out", help="write the plan JSON here (stdout gets a summary)")
    p.add_argument("--png", help="draw the plan to this PNG")
    p.add_argument("--speed-png", help="draw the speed profile (and where zones held the train) to this PNG")
    p.set_defaults(func=_cmd_plan)

    p = command("batch", "plan every mission of a fleet file")
    p.add_argument("fleet", help="fleet file (YAML or JSON)")
    p.add_argument("--out", required=True, help="output folder (resumable)")
    _pool_flags(p)
    p.add_argument("--png", action="store_true", help="a picture per mission and one of all corridors")
    p.add_argument(
        "--vda5050",
        nargs="?",
        const="2.1.0",
        choices=["2.0.0", "2.1.0", "3.0.0"],
        help="also write each solved mission's VDA 5050 order to OUT/orders/ID.json (version 2.1.0 "
        "if none is given)",
    )
    p.add_argument(
        "--time-margin",
        type=float,
        metavar="S",
        help="safety margin (s) between two trains on the same floor (default: the fleet's "
        "time_margin_s, else 5)",
    )
    p.add_argument(
        "--resolve",
        action="store_true",
        help="delay later missions (by priority, then fleet order) by the least that removes every "
        "conflict in time; the delays are in the summary",
    )
    p.set_defaults(func=_cmd_batch)

    p = command("tour", "plan a milk run: stops at stations, each with a vehicle aligned, as one drive")
    p.add_argument("tour", help="tour file (YAML or JSON): map, train, start, stops")
    p.add_argument("--out", required=True, help="output folder (tour.json)")
    _pool_flags(p, "the optimiser's matrix")
    p.add_argument("--cache-dir", help="matrix cache folder (default ~/.cache/trailerplan/matrix)")
    p.set_defaults(func=_cmd_tour)

    p = command("matrix", "drivable lengths, durations and lower bounds between every two stations")
    p.add_argument("map", help="a bundled name or a .yaml/.geojson path")
    p.add_argument("--train", required=True, help="train spec file")
    p.add_argument("--stations", help="comma-separated station names (default: all of the map's)")
    p.add_argument("--route-graph-nodes", metavar="IDS", help="stations from the bundled route graph's nodes")
    p.add_argument(
        "--align",
        default="tractor",
        choices=["tractor", "1", "2", "3", "4", "5", "6"],
        help="the vehicle standing at each station",
    )
    p.add_argument("--seed", type=int, default=1, help="the same seed gives the same matrix")
    p.add_argument("--time-limit", type=float, default=5.0, help="search time limit per pair (s)")
    p.add_argument("--restarts", type=int, default=1, help="new searches per pair for a shorter route")
    p.add_argument("--format", choices=["json", "csv"], default="json", help="output format")
    p.add_argument("--out", help="file to write (default: standard output)")
    _pool_flags(p)
    p.add_argument("--cache-dir", help="matrix cache folder (default ~/.cache/trailerplan/matrix)")
    p.add_argument("--no-cache", action="store_true", help="neither read nor write the cache")
    p.set_defaults(func=_cmd_matrix)

    p = command("audit", "check every edge and turn of a route graph for a train, or sweep a design key")
    p.add_argument("--map", required=True, help="a bundled map name or a .yaml/.geojson path")
    p.add_argument("--train", required=True, help="train spec (YAML or JSON)")
    p.add_argument("--graph", help="Nav2 route-server GeoJSON (default: the bundled map's own route graph)")
    p.add_argument("--out", required=True, help="output folder: audit.json/.csv/.geojson, report.html")
    _pool_flags(p)
    p.add_argument(
        "--clearance", type=float, default=0.0, metavar="X", help="safety margin around every body (m)"
    )
    p.add_argument(
        "--fallback-time",
        type=float,
        metavar="S",
        help="planning time (s) per move that fails as drawn, to learn whether the planner can still "
        "drive it; 0: do not ask (default 2, and 0 with --vary)",
    )
    p.add_argument("--seed", type=int, default=1, help="the planner's seed for those plans")
    p.add_argument(
        "--reversals", action="store_true", help="also audit doubling back at a node onto the lane one came"
    )
    p.add_argument("--png", action="store_true", help="also draw the map coloured by clearance (audit.png)")
    p.add_argument(
        "--vary",
        metavar="KEY=START:STOP:STEP",
        help="sweep a design key instead: hitch_offset, link_length, max_hitch_angle (KEY[I]= for "
        "trailer I only) or trailers (the count); writes sweep.json/.csv/.md/.png",
    )
    p.set_defaults(func=_cmd_audit)

    export = command("export", "hand plans to dispatch systems").add_subparsers(
        dest="export_command", required=True, metavar="FORMAT"
    )

    def vda5050_command(name: str, help_: str, what: str, what_help: str) -> argparse.ArgumentParser:
        # Both exports address one vehicle in one protocol version.
        q = export.add_parser(name, help=help_, description=help_, formatter_class=_Formatter)
        q.add_argument(what, help=what_help)
        q.add_argument(
            "--version", default="2.1.0", choices=["2.0.0", "2.1.0", "3.0.0"], help="VDA 5050 version"
        )
        q.add_argument("--manufacturer", default="trailerplan", help="the vehicle's manufacturer")
        q.add_argument("--serial", default="tugger-1", help="the vehicle's serial number")
        q.add_argument("--out", help=f"write the {name.replace('vda5050', 'order')} here instead of stdout")
        return q

    p = vda5050_command(
        "vda5050",
        "a plan as a VDA 5050 order",
        "plan",
        "plan JSON (from plan --out, or a batch's OUT/plans/ID.json)",
    )
    p.add_argument("--order-id", help="default: the plan's id")
    p.set_defaults(func=_cmd_export_vda5050)
    p = vda5050_command("factsheet", "a train as a VDA 5050 factsheet", "train", "train spec (YAML or JSON)")
    p.add_argument("--speed-max", type=float, default=1.5, help="m/s")
    p.add_argument("--acceleration-max", type=float, default=0.5, help="m/s^2")
    p.add_argument("--deceleration-max", type=float, default=0.8, help="m/s^2")
    p.add_argument("--height-max", type=float, default=1.8, help="m")
    p.add_argument("--max-load-mass", type=float, default=1000.0, help="kg")
    p.set_defaults(func=_cmd_export_factsheet)

    p = command("serve", "run the REST service")
    p.add_argument(
        "--host",
        help="default 127.0.0.1 (env TRAILERPLAN_HOST); any other address wants an API key "
        "(TRAILERPLAN_API_KEY) or --insecure-no-key",
    )
    p.add_argument("--port", type=int, help="default 8000 (env TRAILERPLAN_PORT)")
    p.add_argument("--data-dir", help="where the SQLite file and batch folders live (default ./data)")
    p.add_argument(
        "--database-url",
        help="sqlite:///PATH, or postgresql://USER:PASSWORD@HOST/DB for replicas sharing one store "
        "(env TRAILERPLAN_DATABASE_URL; default: trailerplan.db in the data dir)",
    )
    p.add_argument("--workers", type=int, help="planning worker processes (default: one per core)")
    p.add_argument(
        "--insecure-no-key",
        action="store_true",
        help="serve beyond loopback with no API key: any web page a user on that network opens "
        "could then write maps, trains and plans (env TRAILERPLAN_ALLOW_UNAUTHENTICATED=1)",
    )
    p.set_defaults(func=_cmd_serve)

    db = command("db", "back up and restore the service's store (JSON lines)").add_subparsers(
        dest="db_command", required=True, metavar="ACTION"
    )
    for name, help_, func in (
        ("export", "write every row of the store to FILE (the service may be running)", _cmd_db_export),
        ("import", "add FILE's rows to the store; rows already there (same id) are kept", _cmd_db_import),
    ):
        p = db.add_parser(name, help=help_, description=help_, formatter_class=_Formatter)
        p.add_argument("file", metavar="FILE", help="the JSON-lines file")
        p.add_argument(
            "--data-dir", help="the SQLite store under this dir (default ./data, env TRAILERPLAN_DATA_DIR)"
        )
        p.add_argument(
            "--database-url",
            help="sqlite:///PATH or postgresql://... instead (env TRAILERPLAN_DATABASE_URL)",
        )
        p.set_defaults(func=func)

    maps = command("maps", "list, inspect and draw maps").add_subparsers(
        dest="maps_command", required=True, metavar="ACTION"
    )
    p = maps.add_parser("list", help="the bundled maps")
    p.set_defaults(func=_cmd_maps_list)
    p = maps.add_parser("info", help="one map: bounds, size in cells, obstacle count")
    p.add_argument("map", help="a bundled name or a .yaml/.geojson path")
    p.set_defaults(func=_cmd_maps_info)
    p = maps.add_parser("render", help="draw a map to PNG with metre axes")
    p.add_argument("map", help="a bundled name or a .yaml/.geojson path")
    p.add_argument("--out", required=True, help="PNG file to write")
    p.set_defaults(func=_cmd_maps_render)
    p = maps.add_parser("stations", help="a map's stations: name, x, y, yaw, side")
    p.add_argument("map", help="a bundled name or a .yaml/.geojson path")
    p.set_defaults(func=_cmd_maps_stations)

    p = command("completion", 'print a shell completion script (e.g. eval "$(trailerplan completion bash)")')
    p.add_argument("shell", choices=["bash", "zsh", "tcsh"], help="the shell")
    p.set_defaults(func=_cmd_completion)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    parser = _build_parser()
    args = parser.parse_args(_join_pose_values(sys.argv[1:] if argv is None else argv))
    try:
        code: int = args.func(args)
    except PlanningError as exc:
        print(f"trailerplan {args.command}: error: {exc}", file=sys.stderr)
        return exit_code(exc)
    except KeyboardInterrupt:
        print(f"trailerplan {args.command}: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":
    sys.exit(main())
