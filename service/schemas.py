"""The HTTP edge: pydantic request/response models and their converters to domain values.

Nothing below ``service`` sees pydantic; these models are converted to plain
job dictionaries (and from there to the frozen domain values) here.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from trailerplan.errors import InvalidRequestError
from trailerplan.planner.problem import (
    DEFAULT_GOAL_TOLERANCE_XY,
    DEFAULT_GOAL_TOLERANCE_YAW,
    DEFAULT_STRAIGHT_TOLERANCE,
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
    "ErrorBody",
    "GoalIn",
    "MapRef",
    "OptionsIn",
    "PlanRequest",
    "StartIn",
    "to_job",
]

_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False)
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
    clearance_m: float = Field(0.0, ge=0, le=OPTION_RANGES["clearance_m"][1])
    planner: PlannerName = "rrt"


class MapRef(BaseModel):
    """Exactly one of: a bundled map ``name``, a stored map ``id``, an inline ``geojson`` layout."""

    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(None, max_length=200)
    id: str | None = Field(None, max_length=200)
    geojson: dict[str, Any] | None = None

    @model_validator(mode="after")
    def _exactly_one(self) -> MapRef:
        given = [k for k in ("name", "id", "geojson") if getattr(self, k) is not None]
        if len(given) != 1:
            raise ValueError(f"give exactly one of name, id, geojson (got {given or 'none'})")
        return self


class PlanRequest(BaseModel):
    """``POST /plan``: map, train (a spec, or ``{"id": ...}``), start, goal, options."""

    model_config = ConfigDict(
        extra="forbid",
        json_schema_extra={
            "examples": [
                {
                    "map": {"name": "nav2-warehouse"},
                    "train": {
                        "tractor": {
                            "kind": "car",
                            "min_turning_radius": 1.2,
                            "front": 0.6,
                            "rear": 0.2,
                            "width": 0.6,
                        },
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
                    },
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


class ErrorBody(BaseModel):
    """Every error answer: ``detail`` names the field and the problem.

    A domain error gives an object (``type``, ``message``, ``field``,
    ``problem``, ``vehicle``); request-shape errors give FastAPI's list of
    ``{loc, msg, type}``; the rest a sentence.
    """

    detail: dict[str, Any] | list[Any] | str


ERROR_RESPONSES: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "missing or wrong X-API-Key (when the server has one)"},
    403: {"model": ErrorBody, "description": "a bundled map is read-only"},
    404: {"model": ErrorBody, "description": "unknown map, train or plan"},
    413: {"model": ErrorBody, "description": "request body over the limit"},
    422: {"model": ErrorBody, "description": "invalid input, or a start or goal in collision"},
    503: {"model": ErrorBody, "description": "planning queue full; retry after Retry-After seconds"},
}


def to_job(
    req: PlanRequest,
    map_ref: dict[str, Any],
    train_spec: dict[str, Any],
    default_time: float,
    max_time: float,
) -> dict[str, Any]:
    """The worker's job dictionary for a validated request (time limit resolved and capped)."""
    options = req.options.model_dump()
    given = options.pop("time_limit")
    # The server's default never exceeds its maximum; a limit the client asks for may not either.
    limit = given if given is not None else min(default_time, max_time)
    if limit > max_time:
        raise InvalidRequestError(
            f"must be at most {max_time:g} s (this server's maximum)", field="options.time_limit"
        )
    options["time_limit"] = limit
    start = req.start.model_dump()
    if start["trailer_yaws"] is not None:
        start["trailer_yaws"] = tuple(start["trailer_yaws"])
    # The domain values check every range (yaw in radians, tolerances, options) before any queueing.
    Start(**start)
    Goal(**req.goal.model_dump())
    PlanOptions(**options)
    return {
        "map": map_ref,
        "train": train_spec,
        "start": start,
        "goal": req.goal.model_dump(),
        "options": options,
    }
