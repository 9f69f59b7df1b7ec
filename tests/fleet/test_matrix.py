"""The train-aware matrix on a real pool, and the optimiser against brute force."""

from __future__ import annotations

import itertools
import json
import math
import random
from pathlib import Path

import pytest

from tests.checks import MapTruth, check_plan
from trailerplan.fleet.batch import local_runner
from trailerplan.fleet.matrix import MatrixCache, compute_matrix, optimise_tour, station_points, tour_points
from trailerplan.fleet.order import best_order, exact_order, ortools_order, route_length
from trailerplan.fleet.tours import Tour, plan_tour, tour_from_doc
from trailerplan.kinematics.train import load_train
from trailerplan.maps.bundled import load_map
from trailerplan.maps.refs import BundledMap, MapFile
from trailerplan.planner.planner import Planner
from trailerplan.planner.problem import PlanOptions

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
OPTIONS = PlanOptions(seed=1, time_limit=8, restarts=1)


def _brute(cost, back):
    n = len(cost) - 1
    return min(route_length(cost, p, back) for p in itertools.permutations(range(n)))


@pytest.mark.parametrize("n", [1, 2, 4, 6])
@pytest.mark.parametrize("back", [True, False])
def test_the_exact_order_is_the_best_permutation(n, back):
    rng = random.Random(n * 7 + back)
    for _ in range(5):
        cost = [[0.0 if i == j else rng.uniform(1, 50) for j in range(n + 1)] for i in range(n + 1)]
        order, total = best_order(cost, back)
        assert sorted(order) == list(range(n))
        assert total == pytest.approx(_brute(cost, back))
        assert route_length(cost, order, back) == pytest.approx(total)


def test_ortools_beyond_ten_stops_is_never_worse_than_given_and_finds_the_optimum_of_small_ones():
    rng = random.Random(3)
    pts = [(rng.uniform(0, 40), rng.uniform(0, 25)) for _ in range(8)]
    cost = [[math.dist(a, b) for b in pts] for a in pts]
    assert ortools_order(cost, True, 2.0)[1] == pytest.approx(exact_order(cost, True)[1], rel=1e-3)
    pts = [(rng.uniform(0, 40), rng.uniform(0, 25)) for _ in range(14)]
    cost = [[math.dist(a, b) for b in pts] for a in pts]
    order, total = best_order(cost, True)
    assert len(order) == 13 and total <= route_length(cost, tuple(range(13)), True) + 1e-9


@pytest.fixture(scope="module")
def matrix_setup(tmp_path_factory):
    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    stations = [s for s in m.stations if s.name in ("supermarket", "line-1", "line-3")]
    points = station_points(train, stations)
    cache = MatrixCache(tmp_path_factory.mktemp("matrix"))
    matrix = compute_matrix(
        BundledMap("demo-warehouse"), m.content_hash, train, points, OPTIONS, local_runner(2), cache=cache
    )
    return m, train, points, cache, matrix


def test_every_entry_is_a_valid_plan_no_shorter_than_its_bound(matrix_setup):
    m, train, points, cache, matrix = matrix_setup
    n = len(points)
    planner = Planner(m, train, OPTIONS)
    truth = MapTruth(m)
    for i, j in itertools.permutations(range(n), 2):
        length = matrix.length_m[i][j]
        assert length is not None, matrix.reasons[i][j]
        assert length >= matrix.lower_bound_m[i][j] - 1e-6
        assert matrix.duration_s[i][j] > 0
    # A sample re-planned independently of the pool gives the same plan, and it re-checks clean.
    again = planner.plan(points[0].start, points[1].goal)
    assert again.metrics["length_m"] == pytest.approx(matrix.length_m[0][1])
    assert check_plan(truth, again, points[1].goal) == []
    # The second call is the cache's (its own key), from memory and from disk.
    hit = compute_matrix(
        BundledMap("demo-warehouse"),
        m.content_hash,
        train,
        points,
        OPTIONS,
        lambda jobs: iter(()),
        cache=cache,
    )
    assert hit.cached and hit.length_m == matrix.length_m
    disk = MatrixCache(cache.folder).get(matrix.key)
    assert disk is not None and disk.length_m == matrix.length_m
    csv = matrix.to_csv().splitlines()
    assert csv[0] == "from,to,length_m,duration_s,lower_bound_m,reason" and len(csv) == 1 + n * (n - 1)


def test_an_optimised_tour_is_planned_within_five_percent_of_the_matrix():
    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    doc = {
        "start": "supermarket",
        "order": "optimise",
        "return_to_start": True,
        "stops": ["line-3", "line-1", "line-4"],
    }
    tour, _ = tour_from_doc(doc, m.stations, train)
    points = tour_points(train, tour)
    matrix = compute_matrix(
        BundledMap("demo-warehouse"), m.content_hash, train, points, OPTIONS, local_runner(2)
    )
    chosen, report = optimise_tour(tour, matrix)
    assert isinstance(chosen, Tour) and chosen.order == "given"
    assert report["optimised_length_m"] <= report["given_length_m"] + 1e-9
    assert report["optimised_length_m"] == pytest.approx(_brute(matrix.costs(), True))
    planned = plan_tour(m, train, chosen, OPTIONS)
    assert planned.status == "solved", planned.reason
    assert planned.document["metrics"]["length_m"] == pytest.approx(report["optimised_length_m"], rel=0.05)


def test_unreachable_pairs_are_null_and_say_why(tmp_path):
    # A 30 m x 12 m hall with a walled room (10 m x 6 m inside, no door) in its east half:
    # one station in the open (far enough from the west wall for the straight train to drive
    # in to it, so that the kinematic refusal of a goal does not answer first), one inside the
    # room, where the train stands clear of the walls. Neither way has a path, and each says why.
    def box(x0, y0, x1, y1):
        return [[[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]]

    def feature(role, geometry, **props):
        return {"type": "Feature", "properties": {"role": role, **props}, "geometry": geometry}

    walls = [box(11, 1, 23, 2), box(11, 8, 23, 9), box(11, 2, 12, 8), box(22, 2, 23, 8)]
    layout = {
        "type": "FeatureCollection",
        "features": [
            feature("boundary", {"type": "Polygon", "coordinates": box(0, 0, 30, 12)}),
            *(
                feature("obstacle", {"type": "Polygon", "coordinates": w}, name=f"wall {k}")
                for k, w in enumerate(walls)
            ),
            feature("station", {"type": "Point", "coordinates": [7.0, 5.0]}, name="open", yaw=0.0),
            feature("station", {"type": "Point", "coordinates": [18.0, 5.0]}, name="locked", yaw=0.0),
        ],
    }
    path = tmp_path / "hall.geojson"
    path.write_text(json.dumps(layout))
    m = load_map(path)
    train = load_train(EXAMPLES / "tugger3.yaml")
    points = station_points(train, m.stations)
    matrix = compute_matrix(MapFile(str(path)), m.content_hash, train, points, OPTIONS, local_runner(1))
    assert matrix.names == ("open", "locked")
    for i, j in ((0, 1), (1, 0)):
        assert matrix.length_m[i][j] is None and matrix.duration_s[i][j] is None
        # Answered without a search: on the map eroded by the tractor, no way leads there.
        # (Not a collision: the train stands clear of the walls at both stations.)
        assert "out of reach" in matrix.reasons[i][j] and "no way leads" in matrix.reasons[i][j]
    csv = matrix.to_csv().splitlines()
    assert csv[1].startswith("open,locked,,,") and csv[1].split(",", 5)[5]
