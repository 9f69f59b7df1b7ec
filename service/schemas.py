"""The HTTP edge: pydantic request/response models and their converters to domain values.

Nothing below ``service`` sees pydantic; these models are converted to the
frozen domain values (a :class:`~trailerplan.fleet.jobs.PlanJob`) here, once.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from trailerplan.errors import MAX_LABEL, InvalidInputError, check_label
from trailerplan.fleet.admission import Admission
from trailerplan.fleet.audit import MAX_FALLBACK_TIME_S
from trailerplan.fleet.jobs import PlanJob
from trailerplan.kinematics.train import Train
from trailerplan.maps import refs as maprefs
from trailerplan.planner.problem import (
    DEFAULT_GOAL_TOLERANCE_XY,
    DEFAULT_GOAL_TOLERANCE_YAW,
    DEFAULT_STRAIGHT_TOLERANCE,
    MAX_CLEARANCE,
    MAX_TOLERANCE_XY,
    MAX_TOLERANCE_YAW,
    OPTION_RANGES,
    PLANNERS,
    Goal,
    PlanOptions,
    Start,
)

__all__ = [
    "ERROR_RESPONSES",
    "AuditOptionsIn",
    "AuditOut",
    "AuditRequest",
    "CorridorOut",
    "DiskOut",
    "ErrorBody",
    "ErrorDetail",
    "FeatureCollectionOut",
    "GoalIn",
    "HealthOut",
    "Label",
    "MapLabelOut",
    "MapListOut",
    "MapOut",
    "MapRef",
    "MetricsOut",
    "OptionsIn",
    "OrderOut",
    "PlanOut",
    "PlanRequest",
    "PoolOut",
    "StartIn",
    "TrainListOut",
    "TrainOut",
    "VehicleListOut",
    "VehicleOrderOut",
    "VehicleOut",
    "VehiclePlanIn",
    "VehiclePlanOut",
    "to_job",
]

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)


def _label(value: str) -> str:
    try:
        return check_label(value, "")
    except InvalidInputError:
        raise ValueError(f"must be 1 to {MAX_LABEL} printable characters (no control characters)") from None


# An id or name a client gives: the one label check (printable, 1 to 64 characters), as a type.
Label = Annotated[str, Field(min_length=1, max_length=MAX_LABEL), AfterValidator(_label)]
PlannerName = Literal["rrt", "kpiece", "control-rrt", "control-kpiece"]
assert set(PlannerName.__args__) == set(PLANNERS)  # type: ignore[attr-defined]


class StartIn(BaseModel):
    """Tractor start pose (m, m, rad) and optional trailer headings (rad), front to back."""

    model_config = _STRICT
    x: float
    y: float
    yaw: float
    trailer_yaws: list[float] | None = Field(None, max_length=64)


class GoalIn(BaseModel):
    """Tractor goal pose and tolerances."""

    model_config = _STRICT
    x: float
    y: float
    yaw: float
    tolerance_xy: float = Field(DEFAULT_GOAL_TOLERANCE_XY, gt=0, le=MAX_TOLERANCE_XY)
    tolerance_yaw: float = Field(DEFAULT_GOAL_TOLERANCE_YAW, gt=0, le=MAX_TOLERANCE_YAW)
    straight_train: bool = False
    straight_tolerance: float = Field(DEFAULT_STRAIGHT_TOLERANCE, gt=0, le=MAX_TOLERANCE_YAW)


class OptionsIn(BaseModel):
    """Planning options; ``time_limit`` defaults to the server's and is capped by its maximum."""

    model_config = _STRICT
    time_limit: float | None = Field(None, gt=0)
    seed: int = Field(1, ge=OPTION_RANGES["seed"][0], le=OPTION_RANGES["seed"][1])
    clearance_m: float = Field(PlanOptions().clearance_m, ge=0, le=OPTION_RANGES["clearance_m"][1])
    planner: PlannerName = "rrt"
    smooth_curvature: bool = Field(
        True, description="drive the path with continuous curvature (false: the Dubins path, timed)"
    )
    restarts: int = Field(
        PlanOptions().restarts,
        ge=0,
        le=OPTION_RANGES["restarts"][1],
        description=(
            "new searches after the first solution, RRT along the obstacle heuristic's corridor "
            "(by turns with KPIECE on short missions), for a shorter route"
        ),
    )


class MapRef(BaseModel):
    """Exactly one of: a bundled map ``name``, a stored map ``id``, an inline ``geojson`` layout."""

    model_config = ConfigDict(extra="forbid")
    name: Label | None = None
    id: Label | None = None
    geojson: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> MapRef:
        given = [k for k in ("name", "id", "geojson") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of name, id, geojson (got {given or 'none'})")
        return self


# The benchmark train (examples/tugger3.yaml), the examples' train in the OpenAPI document.
EXAMPLE_TRAIN: dict[str, Any] = {
    "tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
    "trailers": [
        {
            "hitch": "off_axle",
            "hitch_offset": 0.5,
            "link_length": 0.5,
            "front": 0.3,
            "rear": 0.35,
            "width": 0.6,
            "max_hitch_angle": 1.3,
        }
    ]
    * 3,
}


class PlanRequest(BaseModel):
    """``POST /plan``: map, train (a spec, or ``{"id": ...}``), start, goal, options."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "map": {"name": "nav2-warehouse"},
                    "train": EXAMPLE_TRAIN,
                    "start": {"x": 6.0, "y": -23.3, "yaw": 0.0},
                    "goal": {"x": -5.5, "y": -8.0, "yaw": 1.5708, "straight_train": True},
                    "options": {"time_limit": 5, "seed": 1},
                }
            ]
        },
    )
    map: MapRef
    train: dict[str, Any]
    start: StartIn
    goal: GoalIn
    options: OptionsIn = OptionsIn()


class ErrorDetail(BaseModel):
    """One problem: the field at fault (a dotted path, or null), the message and the request's id."""

    field: str | None
    message: str
    request_id: str
    type: str | None = Field(None, description="the domain error's class, e.g. GoalInCollision")
    problem: str | None = Field(None, description="the message without the field and source")
    vehicle: int | None = Field(None, description="the vehicle at fault (0 the tractor)")


class ErrorBody(BaseModel):
    """Every 4xx and 5xx answer: one problem, or a list of them for a body that fails validation."""

    detail: ErrorDetail | list[ErrorDetail]


# -- responses -----------------------------------------------------------------
class PoolOut(BaseModel):
    """The planning pool as ``/health`` sees it."""

    state: Literal["ok", "starting", "rebuilding"] = Field(
        description="starting: workers still warming up; rebuilding: a worker that died is being replaced"
    )
    workers: int
    worker_pids: list[int]
    restarts: int
    in_flight: int
    queue_size: int


class LinkOut(BaseModel):
    """The server's MQTT link to its vehicles."""

    configured: bool
    connected: bool
    connects: int = 0
    disconnects: int = 0
    received: int = 0
    dropped: int = Field(0, description="messages dropped: oversized, malformed or not a followed vehicle's")
    dropped_oversized: int = 0
    dropped_malformed: int = 0
    dropped_foreign: int = 0
    listener_errors: int = 0
    followed: int = 0


class DiskOut(BaseModel):
    """The data dir's file system as ``/health`` sees it."""

    state: Literal["ok", "low"] = Field(description="low: under min_free_bytes free, and writes answer 507")
    free_bytes: int
    min_free_bytes: int


class HealthOut(BaseModel):
    """``ok``, or ``degraded`` (with status 503) while the pool is rebuilt or the disk is low."""

    status: Literal["ok", "degraded"]
    pool: PoolOut
    vehicle_link: LinkOut | None = Field(None, description="the MQTT link to vehicles, when a broker is set")
    disk: DiskOut


class CorridorOut(BaseModel):
    """The train's reach to each side of the tractor's path, per sample (m)."""

    s: list[float]
    left_m: list[float]
    right_m: list[float]


class MetricsOut(BaseModel):
    """Figures of the plan (solved) or of the search (no path)."""

    model_config = ConfigDict(extra="forbid")
    length_m: float | None = None
    planning_time_s: float | None = None
    optimize_time_s: float | None = None
    total_time_s: float | None = None
    min_clearance_m: float | None = Field(None, description="smallest gap beyond the clearance margin")
    max_hitch_angle_rad: float | None = None
    max_offtracking_m: list[float] | None = None
    corridor_width_m: float | None = None
    samples: int | None = None
    motions_checked: int | None = None
    stop_cause: str | None = None
    closest_approach_m: float | None = None
    duration_s: float | None = Field(None, description="time from departure to arrival at rest (s)")
    max_speed_mps: float | None = None
    max_lateral_accel_mps2: float | None = Field(None, description="largest v²κ of any vehicle (m/s²)")
    curvature_continuous: bool | None = Field(
        None, description="whether the tractor's curvature was smoothed to its rate limit"
    )
    max_curvature_rate_per_m2: float | None = Field(None, description="largest |dκ/ds| of the tractor (1/m²)")
    lower_bound_m: float | None = Field(
        None, description="no path of the tractor to the goal is shorter (the obstacle heuristic's bound, m)"
    )
    length_over_lower_bound: float | None = Field(None, description="length_m / lower_bound_m")
    candidates: int | None = Field(None, description="searches whose routes were compared (anytime)")
    restarts: int | None = Field(None, description="the restarts option the plan had")
    restarts_forked: int | None = Field(
        None, ge=0, description="of the restarts taken, how many a forked helper made (restart_processes=2)"
    )
    turn_changes_per_10m: float | None = Field(
        None, description="left-to-right or right-to-left turning changes per 10 m of path"
    )
    total_turning_rad: float | None = Field(None, description="sum of the tractor's absolute heading changes")
    zone_slowed_m: float | None = Field(
        None, description="path length over which a speed zone held the train (m)"
    )
    timings_s: dict[str, float] | None = Field(
        None,
        description=(
            "seconds per stage: setup, heuristic, search, restarts, shortcut, verify, drive, assemble"
        ),
    )


class FeatureCollectionOut(BaseModel):
    """GeoJSON FeatureCollection in local metres of the map frame (see ``coordinate_system``)."""

    type: Literal["FeatureCollection"]
    coordinate_system: dict[str, str]
    features: list[dict[str, Any]]


class ExplanationOut(BaseModel):
    """Why a plan is over 1.5x its lower bound, or why there is none, and where."""

    kind: Literal[
        "goal_lane",
        "detour",
        "unreachable",
        "kinematic",
        "time_limit",
        "clearance",
        "cancelled",
        "final_check",
    ]
    message: str
    x: float = Field(description="the place the message speaks of (map frame, m)")
    y: float


class NarrowestOut(BaseModel):
    """Where a path passes closest to the map, and how close (the largest margin it keeps)."""

    x: float
    y: float
    clearance_m: float


class PlanOut(BaseModel):
    """A plan: the JSON ``trailerplan plan --out`` writes, plus its stored ``id``."""

    status: Literal["solved", "no_path"]
    poses: list[list[list[float]]] = Field(description="samples x vehicles x [x, y, yaw]")
    s: list[float]
    t: list[float] | None = Field(None, description="time of every sample from departure (s)")
    v: list[float] | None = Field(None, description="tractor speed at every sample (m/s)")
    kappa: list[float] | None = Field(None, description="tractor curvature at every sample (1/m)")
    zone_limit_mps: list[float | None] | None = Field(
        None, description="the speed zones' limit at every sample (m/s; null where no zone holds the train)"
    )
    footprints: FeatureCollectionOut
    corridor: CorridorOut
    metrics: MetricsOut
    inputs: dict[str, Any]
    reason: str | None = None
    explanation: ExplanationOut | None = None
    largest_feasible_clearance_m: float | None = Field(
        None,
        description=(
            "no path keeps the asked clearance_m: the largest smaller margin (halving down to 0) with "
            "which a path was found"
        ),
    )
    narrowest: NarrowestOut | None = Field(None, description="that path's narrowest place")
    id: str


class StationOut(BaseModel):
    """A station: where a vehicle stands to hand over a cart."""

    name: str
    x: float
    y: float
    yaw: float = Field(description="direction of travel past it (rad)")
    side: Literal["left", "right"] | None = None


class StationListOut(BaseModel):
    """A map's stations."""

    map: str
    stations: list[StationOut]


class TourMetricsOut(MetricsOut):
    """A tour's figures: a plan's, and its legs, driving and dwelling time, worst alignment."""

    legs: int | None = None
    drive_s: float | None = Field(None, description="time spent driving (s)")
    dwell_s: float | None = Field(None, description="time spent standing at stops (s)")
    max_align_error_m: float | None = Field(None, description="worst aligned vehicle centre off its station")


class TourOut(PlanOut):
    """A milk run: one plan document for the whole drive, with its legs and stops under ``tour``."""

    id: str | None = None  # type: ignore[assignment]
    metrics: TourMetricsOut
    tour: dict[str, Any] = Field(description="legs (index ranges), stops (arrive_s, depart_s, alignment)")


class TourNoPathOut(BaseModel):
    """A tour with a leg that could not be planned: which stop, and why."""

    status: Literal["no_path"]
    failed_stop: Any = Field(description="the stop whose leg has no path")
    reason: str | None = None


class MatrixOut(BaseModel):
    """Every ordered pair of stations: ``length_m[i][j]`` from station i to j, null where no path."""

    stations: list[str]
    length_m: list[list[float | None]]
    duration_s: list[list[float | None]]
    lower_bound_m: list[list[float | None]]
    reasons: list[list[str]]
    key: str = Field(description="the cache key: map, train, stations and options")
    elapsed_s: float
    cached: bool


class MatrixJobOut(BaseModel):
    """A large matrix run as a job: ``progress`` is pairs done of all; ``matrix`` comes when it is done."""

    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled"]
    created: float = Field(description="when it was submitted (Unix time, s)")
    elapsed_s: float
    pairs: int = Field(description="ordered pairs of stations to plan")
    done: int = Field(description="pairs planned so far")
    progress: float = Field(ge=0, le=1, description="done / pairs")
    error: str | None = None
    matrix: MatrixOut | None = Field(None, description="POST /matrix's answer, once done")


class PlanSummaryOut(BaseModel):
    """One stored plan in a list."""

    id: str
    created: float = Field(description="when it was stored (Unix time, s)")
    status: Literal["solved", "no_path"]
    map: str | None
    train: str | None
    length_m: float | None


class PlanListOut(BaseModel):
    """A page of stored plans, newest first."""

    plans: list[PlanSummaryOut]
    total: int
    limit: int
    offset: int
    next_offset: int | None = Field(description="offset of the next page, or null on the last")


class JobProgressOut(BaseModel):
    """How a job is getting on (fields are null until the worker reports them)."""

    stage: Literal["loading", "search", "optimize", "drive"] | None = None
    planning_s: float | None = Field(None, description="seconds the worker has planned")
    motions_tried: int | None = None
    best_length_m: float | None = Field(None, description="the best path so far (m), once there is one")
    lower_bound_m: float | None = Field(
        None, description="a lower bound on the length, when the planner gives one"
    )


class JobOut(BaseModel):
    """An async planning job."""

    id: str
    status: Literal["queued", "running", "solved", "no_path", "error", "cancelled", "interrupted"]
    created: float = Field(description="when it was posted (Unix time, s)")
    elapsed_s: float = Field(description="since it was posted, to now or to its end (s)")
    progress: JobProgressOut
    plan_id: str | None = Field(None, description="the stored plan, once solved or no_path")
    plan_url: str | None = None
    error: dict[str, Any] | None = Field(None, description="for status error: field and message")
    reason: str | None = Field(
        None, description="why it was interrupted (the server stopped; kept when it runs again)"
    )


class BatchOut(BaseModel):
    """A fleet batch run by the server; ``summary`` grows as missions finish."""

    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
    created: float
    missions: int
    done: int
    error: str | None = None
    reason: str | None = Field(
        None, description="why it was interrupted (the server stopped; kept when it runs again)"
    )
    summary: dict[str, Any] | None = Field(
        None, description="the summary trailerplan batch writes (summary.json), as far as it has got"
    )


_VDA_NAME = r"^[A-Za-z0-9_.:-]+$"
VdaVersion = Literal["2.0.0", "2.1.0", "3.0.0"]


class AuditOptionsIn(BaseModel):
    """How to audit (the ranges of :class:`~trailerplan.fleet.audit.AuditOptions`)."""

    model_config = _STRICT
    clearance_m: float = Field(0.0, ge=0, le=MAX_CLEARANCE, description="safety margin around every body (m)")
    fallback_time_s: float = Field(
        2.0,
        ge=0,
        le=MAX_FALLBACK_TIME_S,
        description="planning time per move that fails as drawn (s; 0: do not ask the planner)",
    )
    seed: int = Field(
        1,
        ge=OPTION_RANGES["seed"][0],
        le=OPTION_RANGES["seed"][1],
        description="the planner's seed for those plans",
    )
    reversals: bool = Field(False, description="also audit doubling back at a node onto the lane one came")


class AuditRequest(BaseModel):
    """``POST /audits``: a map, a train (a spec, or ``{"id": ...}``) and a Nav2 route graph."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "map": {"name": "nav2-warehouse"},
                    "train": EXAMPLE_TRAIN,
                    "options": {"fallback_time_s": 2},
                }
            ]
        },
    )
    map: MapRef
    train: dict[str, Any]
    graph: dict[str, Any] | None = Field(
        None,
        description="Nav2 route-server GeoJSON (Point nodes, LineString edges with startid and endid); "
        "default: the bundled map's own route graph",
    )
    options: AuditOptionsIn = AuditOptionsIn()


class AuditOut(BaseModel):
    """A route audit run by the server; ``summary`` comes when it is done."""

    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
    created: float
    moves: int = Field(description="edges and turns to check")
    done: int = Field(description="moves checked so far")
    error: str | None = None
    reason: str | None = Field(
        None, description="why it was interrupted (the server stopped; kept when it runs again)"
    )
    summary: dict[str, Any] | None = Field(
        None, description="the summary trailerplan audit prints (audit.json's summary), once done"
    )
    results: dict[str, str] | None = Field(None, description="where the results are, once done")


class DispatchIn(BaseModel):
    """Which vehicle gets the plan's order, and in which VDA 5050 version."""

    model_config = _STRICT
    manufacturer: str = Field(min_length=1, max_length=100, pattern=_VDA_NAME)
    serialNumber: str = Field(min_length=1, max_length=100, pattern=_VDA_NAME)
    version: VdaVersion | None = Field(
        None,
        description="unset: the version TRAILERPLAN_VEHICLES names for the vehicle, else its factsheet's, "
        "else its state's, else the server's vda_version",
    )
    force: bool = Field(
        False, description="send a new order even if this plan went to this vehicle within the window"
    )
    release_ahead: int | None = Field(
        None,
        ge=1,
        le=1000,
        description="order release: keep only this many nodes ahead of the vehicle released (the base), "
        "the rest as horizon; order updates (orderUpdateId + 1) extend the base as it passes nodes",
    )


class VehicleErrorOut(BaseModel):
    """A vehicle's error, verbatim (VDA 5050 field names)."""

    errorType: str
    errorLevel: str
    errorDescription: str
    errorReferences: list[dict[str, str]]


class OrderEventOut(BaseModel):
    """One step of an order's life."""

    status: str
    at: float = Field(description="Unix time (s)")


class VehicleOrderOut(BaseModel):
    """An order sent to a vehicle, and where it stands by the vehicle's own states."""

    id: str = Field(description="the orderId")
    status: Literal[
        "sent", "accepted", "rejected", "running", "finished", "cancelled", "failed", "unacknowledged"
    ]
    manufacturer: str
    serialNumber: str
    version: VdaVersion
    plan_id: str
    topic: str
    orderId: str
    headerId: int
    timestamp: str = Field(description="the order's timestamp (ISO 8601 UTC)")
    sent_at: float = Field(description="when it was published (Unix s)")
    updated: float = Field(description="when it last changed (Unix s)")
    nodes_done: int
    nodes_total: int
    released_nodes: int = Field(description="nodes released to the vehicle so far (the base)")
    release_ahead: int | None
    order_update_id: int = Field(description="the orderUpdateId last sent")
    last_node_id: str = Field(description="the vehicle's lastNodeId while on this order")
    cancel_requested: bool
    error: VehicleErrorOut | None = Field(
        None, description="the vehicle's error that rejected or failed the order, verbatim"
    )
    reason: str | None = Field(None, description="why it failed, when no error of the vehicle's says")
    history: list[OrderEventOut]
    url: str
    events_url: str


class OrderListOut(BaseModel):
    """A page of orders, newest first."""

    orders: list[VehicleOrderOut]
    total: int
    limit: int
    offset: int
    next_offset: int | None


class PositionOut(BaseModel):
    """A vehicle's reported agvPosition."""

    x: float
    y: float
    theta: float
    mapId: str
    positionInitialized: bool


class ConnectionOut(BaseModel):
    """A vehicle's last connection message."""

    state: Literal["ONLINE", "OFFLINE", "CONNECTIONBROKEN", "HIBERNATING"]
    timestamp: str
    received_at: float | None


class VehicleVersionOut(BaseModel):
    """The VDA 5050 version the server speaks to a vehicle, and who said so."""

    version: VdaVersion
    source: Literal["request", "settings", "factsheet", "state", "default"]


class VehicleOut(BaseModel):
    """A vehicle as its last messages describe it."""

    manufacturer: str
    serialNumber: str
    followed: bool
    version: VehicleVersionOut
    connection: ConnectionOut | None
    position: PositionOut | None
    driving: bool | None
    paused: bool | None
    order_id: str | None = Field(description="the orderId its last state carries")
    last_node_id: str | None
    current_order: VehicleOrderOut | None = Field(description="that order, when it is one of this server's")
    errors: list[VehicleErrorOut]
    state: dict[str, Any] | None = Field(description="its last state message, verbatim")
    state_received_at: float | None
    messages: int = Field(description="well-formed messages from it since the server started")
    url: str


class VehicleListOut(BaseModel):
    """Every vehicle followed or heard from, and the link."""

    vehicles: list[VehicleOut]
    link: LinkOut


class VehiclePlanIn(BaseModel):
    """``POST /vehicles/{m}/{s}/plan``: a goal; the start is the vehicle.

    ``map`` and ``train`` default to those of the plan the vehicle is (or last was) executing.
    """

    model_config = ConfigDict(extra="forbid")
    goal: GoalIn
    map: MapRef | None = None
    train: dict[str, Any] | None = None
    options: OptionsIn = OptionsIn()


class VehicleStartOut(BaseModel):
    """Where the re-plan started."""

    x: float
    y: float
    yaw: float
    mapId: str
    trailer_yaws: list[float] | None
    trailer_yaws_from: Literal["plan", "straight"] = Field(
        description="plan: the executing plan at the vehicle's progress; straight: no such plan"
    )
    order_id: str | None
    plan_id: str | None
    progress_s: float | None = Field(description="how far along the executing plan the vehicle was (m)")
    off_plan_m: float | None = Field(description="how far the vehicle was from that plan's path (m)")
    reason: str | None


class VehiclePlanOut(BaseModel):
    """The new plan, from where the vehicle is."""

    start: VehicleStartOut
    plan: PlanOut
    plan_url: str
    dispatch_url: str


class MapLabelOut(BaseModel):
    """A named rack or zone of a layout, at a point inside it."""

    name: str
    role: Literal["obstacle", "keepout"]
    x: float
    y: float


class MapOut(BaseModel):
    """A bundled or stored map's summary."""

    id: str
    name: str
    source: str
    kind: Literal["ros", "geojson"]
    resolution_m: float
    bounds: list[float] = Field(description="xmin, ymin, xmax, ymax of the free floor (m)")
    extent: list[float] | None = Field(None, description="xmin, ymin, xmax, ymax of the whole raster (m)")
    size_cells: dict[str, int] | None = None
    obstacle_count: int | None = None
    obstacle_shapes: str | None = None
    feature_count: int | None = None
    labels: list[MapLabelOut] | None = Field(
        None, description="a layout's named racks and zones, for the viewer (at most 500)"
    )
    read_only: bool


class MapListOut(BaseModel):
    """Bundled maps first, then stored ones."""

    maps: list[MapOut]


class TrainOut(BaseModel):
    """A stored train and its validated spec."""

    id: str
    name: str
    spec: dict[str, Any]


class TrainListOut(BaseModel):
    """Stored trains, oldest first."""

    trains: list[TrainOut]


class OrderOut(BaseModel):
    """A VDA 5050 order (validates against the official schema of its version)."""

    model_config = ConfigDict(extra="allow")
    headerId: int
    timestamp: str
    version: str
    manufacturer: str
    serialNumber: str
    orderId: str
    orderUpdateId: int
    nodes: list[dict[str, Any]]
    edges: list[dict[str, Any]]


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "missing or wrong X-API-Key (when the server has one)"},
    403: {
        "model": ErrorBody,
        "description": "a bundled map is read-only, or a browser sent a write from another site's page",
    },
    404: {"model": ErrorBody, "description": "unknown map, train or plan"},
    413: {"model": ErrorBody, "description": "request body over the limit"},
    415: {
        "model": ErrorBody,
        "description": "a body of a content type the route does not declare (JSON routes: application/json)",
    },
    422: {"model": ErrorBody, "description": "invalid input, or a start or goal in collision"},
    500: {"model": ErrorBody, "description": "an internal error; the log has it under the request id"},
    503: {"model": ErrorBody, "description": "queue full or a worker died; retry after Retry-After seconds"},
    507: {"model": ErrorBody, "description": "the server's disk is full: nothing was stored"},
}


def to_job(req: PlanRequest, map_ref: maprefs.MapRef, train: Train, admission: Admission) -> PlanJob:
    """The worker's job for a validated request, its time limit resolved by the server's admission.

    The domain values check every range (yaw in radians, tolerances, options) here,
    before any queueing; the worker receives them as they are. A batch's missions
    pass the same :class:`~trailerplan.fleet.admission.Admission`.
    """
    options = req.options.model_dump()
    limit = admission.time_limit(options.pop("time_limit"))
    start = req.start.model_dump()
    if start["trailer_yaws"] is not None:
        start["trailer_yaws"] = tuple(start["trailer_yaws"])
    return PlanJob(
        map_ref,
        train,
        Start(**start),
        Goal(**req.goal.model_dump()),
        PlanOptions(**options, time_limit=limit),
    )
