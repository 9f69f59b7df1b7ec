"""The order of a tour's stops: exact up to :data:`EXACT_STOPS` stops, OR-Tools' routing solver beyond.

Both work on a cost matrix over ``[start, stop 1, ..., stop n]`` (row ``i`` to column
``j``; ``inf`` where there is no path), keep the start first, and with ``back`` add
the way from the last stop back to the start.

>>> import math
>>> cost = [[0, 1, 9, 9], [9, 0, 1, 9], [9, 9, 0, 1], [1, 9, 9, 0]]
>>> best_order(cost, back=True)
((0, 1, 2), 4.0)
>>> route_length(cost, (2, 1, 0), back=True)
36.0
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

from trailerplan.errors import InvalidRequestError

__all__ = ["EXACT_STOPS", "best_order", "exact_order", "ortools_order", "route_length"]

# Held-Karp costs 2^n n^2 steps: 10 stops are 100 k, 15 would be 7 M (seconds of Python).
EXACT_STOPS = 10
# OR-Tools' arc costs are integers: millimetres; a missing path costs more than any tour.
_SCALE = 1000.0
_NO_ARC = 10**12


def route_length(cost: Sequence[Sequence[float]], order: Sequence[int], back: bool) -> float:
    """The cost of visiting stops ``order`` (0-based stop indices) from the start, and back if asked."""
    nodes = [0, *(i + 1 for i in order)] + ([0] if back else [])
    return float(sum(cost[a][b] for a, b in itertools.pairwise(nodes)))


def exact_order(cost: Sequence[Sequence[float]], back: bool) -> tuple[tuple[int, ...], float]:
    """The shortest order by dynamic programming over subsets (Held-Karp)."""
    n = len(cost) - 1
    full = (1 << n) - 1
    best: dict[tuple[int, int], tuple[float, int]] = {}
    for j in range(n):
        best[(1 << j, j)] = (float(cost[0][j + 1]), -1)
    for mask in range(1, full + 1):
        for j in range(n):
            if not mask >> j & 1 or (mask, j) not in best:
                continue
            here, _ = best[(mask, j)]
            if math.isinf(here):
                continue
            for k in range(n):
                if mask >> k & 1:
                    continue
                nxt = (mask | 1 << k, k)
                c = here + float(cost[j + 1][k + 1])
                if c < best.get(nxt, (math.inf, -1))[0]:
                    best[nxt] = (c, j)
    total, last = math.inf, -1
    for j in range(n):
        c = best.get((full, j), (math.inf, -1))[0] + (float(cost[j + 1][0]) if back else 0.0)
        if c < total:
            total, last = c, j
    if last < 0:
        return tuple(range(n)), math.inf
    order = []
    mask = full
    while last >= 0:
        order.append(last)
        mask, last = mask & ~(1 << last), best[(mask, last)][1]
    return tuple(reversed(order)), total


def ortools_order(
    cost: Sequence[Sequence[float]], back: bool, time_limit_s: float = 5.0
) -> tuple[tuple[int, ...], float]:
    """An order by OR-Tools' routing solver (guided local search within ``time_limit_s``)."""
    from ortools.constraint_solver import pywrapcp, routing_enums_pb2

    n = len(cost)
    # Without the way back, the route ends at a dummy node every stop reaches for free.
    size = n if back else n + 1
    end = 0 if back else n

    def arc(a: int, b: int) -> int:
        if not back and (a == end or b == end):
            return 0 if b == end and a != end else _NO_ARC
        c = float(cost[a][b])
        return _NO_ARC if math.isinf(c) else round(c * _SCALE)

    manager = pywrapcp.RoutingIndexManager(size, 1, [0], [end])
    routing = pywrapcp.RoutingModel(manager)
    cb = routing.RegisterTransitCallback(lambda i, j: arc(manager.IndexToNode(i), manager.IndexToNode(j)))
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
    params.time_limit.FromMilliseconds(int(time_limit_s * 1000))
    solution = routing.SolveWithParameters(params)
    if solution is None:
        return tuple(range(n - 1)), math.inf
    order = []
    index = routing.Start(0)
    while not routing.IsEnd(index):
        node = manager.IndexToNode(index)
        if node not in (0, end):
            order.append(node - 1)
        index = solution.Value(routing.NextVar(index))
    found = tuple(order)
    return found, route_length(cost, found, back)


def best_order(cost: Sequence[Sequence[float]], back: bool) -> tuple[tuple[int, ...], float]:
    """The shortest order found: exact up to :data:`EXACT_STOPS` stops, OR-Tools beyond.

    Raises:
        InvalidRequestError: no order reaches every stop (some stop has no path to or from it).
    """
    n = len(cost) - 1
    order, total = exact_order(cost, back) if n <= EXACT_STOPS else ortools_order(cost, back)
    if math.isinf(total):
        raise InvalidRequestError("no order of the stops has a path between every two in turn", field="order")
    return order, total
