"""A planner for repeated queries on one map with one train: the per-map work done once.

:func:`trailerplan.plan` is the one-shot form and rebuilds everything per call;
a :class:`Planner` keeps the map's geometry and distance fields, the obstacle
heuristic's graphs and fields, and the collision world (with its FCL tree of the
map) between calls, in bounded caches of its own keyed by content hash. The
compiled kernels are process-wide (numba's), built by the first plan or by
:func:`~trailerplan.planner.plan.warm_up`.

>>> from trailerplan.planner.planner import Planner
>>> tugger = {"tractor": {"kind": "car", "min_turning_radius": 1.2, "front": 0.6, "rear": 0.2, "width": 0.6},
...           "trailers": [{"hitch": "off_axle", "hitch_offset": 0.5, "link_length": 0.5,
...                         "front": 0.3, "rear": 0.35, "width": 0.6}] * 2}
>>> planner = Planner("demo-warehouse", tugger, seed=3)
>>> first = planner.plan((6, 4, 0), (12, 4, 0))
>>> again = planner.plan((6, 4, 0), (12, 4, 0))
>>> first.status, bool((first.poses == again.poses).all())   # same seed, same plan
('solved', True)
>>> planner.plan((6, 4, 0), (19.75, 19.5, 1.5708), straight_train=True).metrics["timings_s"]["search"] >= 0
True
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.train import Train, as_train
from trailerplan.maps.bundled import as_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.maps.model import DEFAULT_LIMITS, GridMap, MapLimits
from trailerplan.planner.heuristic import HeuristicCache
from trailerplan.planner.plan import Plan, PlanCaches, Progress, WorldCache, plan
from trailerplan.planner.problem import Goal, PlanOptions, Start, as_goal, as_start, split_settings

__all__ = ["Planner"]


class Planner:
    """Plans on one map for one train, reusing every per-map and per-train precomputation.

    Args:
        map: A :class:`GridMap`, a bundled name, a map file or a GeoJSON layout mapping.
        train: A :class:`Train`, a spec file or a spec mapping.
        options: The default :class:`PlanOptions` of every plan.
        limits: Map limits, for a map given by name or file.
        capacity: How many maps' worth of geometry, heuristic graphs and worlds to keep
            (more than one once plans vary the clearance).
        restart_processes: 2 runs a long mission's first restarts in a forked copy of
            this process while it searches: the same plans, sooner on a free core
            (:func:`~trailerplan.planner.plan.plan`).
        **settings: Settings (:data:`~trailerplan.planner.problem.SETTINGS`) over ``options``,
            such as ``seed=3``.

    Raises:
        InvalidInputError: an invalid map, train or option (the message names it).
    """

    def __init__(
        self,
        map: str | Path | Mapping[str, Any] | GridMap,
        train: str | Path | Mapping[str, Any] | Train,
        options: PlanOptions = PlanOptions(),  # noqa: B008 - frozen value
        *,
        limits: MapLimits = DEFAULT_LIMITS,
        capacity: int = 2,
        restart_processes: int = 1,
        **settings: Any,
    ):
        self.map = as_map(map, limits)
        self.train = as_train(train)
        goal_kw, _ = split_settings(settings, field="options", every_option=True)
        if goal_kw:
            raise TypeError(f"goal settings belong in plan(): {', '.join(goal_kw)}")
        self.options = replace(options, **settings)
        if restart_processes not in (1, 2):
            raise InvalidRequestError(f"1 or 2, not {restart_processes!r}", field="restart_processes")
        self.restart_processes = restart_processes
        self.caches = PlanCaches(
            geometry=GeometryCache(capacity),
            heuristics=HeuristicCache(capacity),
            worlds=WorldCache(capacity),
        )

    def plan(
        self,
        start: Start | Sequence[float] | Mapping[str, Any],
        goal: Goal | Sequence[float] | Mapping[str, Any],
        *,
        should_stop: Callable[[], bool] = lambda: False,
        progress: Callable[[Progress], None] | None = None,
        **settings: Any,
    ) -> Plan:
        """Plan from ``start`` to ``goal`` with this planner's options, ``settings`` over them.

        Args:
            start: ``(x, y, yaw)`` (m, m, rad), a mapping or a :class:`Start`.
            goal: ``(x, y, yaw)``, a mapping or a :class:`Goal`.
            should_stop: Polled during the search; ``True`` cancels it (``no_path``).
            progress: Hears how the work goes.
            **settings: Goal tolerances and any :class:`PlanOptions` field for this plan alone.

        Returns:
            A :class:`Plan` (``solved`` or ``no_path``), as :func:`trailerplan.plan` gives.
        """
        goal_kw, _ = split_settings(settings, field="options", every_option=True)
        own = {k: v for k, v in settings.items() if k not in goal_kw}
        options = replace(self.options, **own) if own else self.options
        return plan(
            self.map,
            self.train,
            as_start(start),
            as_goal(goal, goal_kw),
            options,
            should_stop=should_stop,
            progress=progress,
            caches=self.caches,
            restart_processes=self.restart_processes,
        )
