"""The route audit: verdicts on a hand-made hall, an independent re-check on nav2-warehouse, the outputs.

The re-check shares nothing with the audit but the move's polyline: the
corners are rounded here (tests/checks.py ``fillet_route``), the trailers
rolled out again at 2 mm, and every body checked against the map's exact
geometry with shapely (``check_bodies``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import random

import numpy as np
import pytest

from tests.checks import MapTruth, check_bodies, fillet_route
from tests.scenes import AUDIT_PILLAR, audit_graph, audit_layout, benchmark_train, make_train
from trailerplan.errors import InvalidRequestError
from trailerplan.fleet.audit import (
    AuditOptions,
    MoveTask,
    build_moves,
    check_move,
    count_moves,
    local_runner,
    run_audit,
    serial_runner,
    write_audit,
)
from trailerplan.kinematics.rollout import rollout, wrap_angle
from trailerplan.maps.bundled import load_map, route_graph_path
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.maps.refs import BundledMap, InlineLayout
from trailerplan.maps.routegraph import load_route_graph, route_graph_from_doc

NO_PLANNER = AuditOptions(fallback_time_s=0.0)


@pytest.fixture(scope="module")
def hall():
    ref = InlineLayout(audit_layout(), "audit-hall")
    return ref, layout_from_geojson(audit_layout(), name="audit-hall")


@pytest.fixture(scope="module")
def hall_audit(hall):
    ref, _ = hall
    return run_audit(
        ref, benchmark_train(), route_graph_from_doc(audit_graph(), "hall"), NO_PLANNER, serial_runner
    )


def _by_id(audit):
    return {m.id: (m, r) for m, r in zip(audit.moves, audit.results, strict=True)}


def test_every_move_of_the_hall_gets_the_verdict_its_geometry_gives(hall_audit):
    got = {k: r.verdict for k, (_, r) in _by_id(hall_audit).items()}
    # 9 edges, 9 turns; 5 -> 6 -> 5 and 6 -> 5 -> 6 double back, no turn a route takes.
    assert len(got) == 18 and hall_audit.reversals_skipped == 2
    expected = {
        "edge:10": "blocked",  # the pillar stands 0.2 m off the lane, the train reaches 0.3 m
        "turn:14>10": "blocked",  # ... and the turn onto that lane runs on into it
        "edge:16": "blocked",  # a dead end: straight behind node 5, the train stands in the wall
        "edge:18": "limit",  # 90° after 1 m of edge 17: no room for a 1.2 m arc
        "turn:17>18": "limit",
    }
    for ident, verdict in got.items():
        assert verdict == expected.get(ident, "drivable"), ident


def test_first_contacts_name_the_vehicle_and_the_place(hall_audit):
    moves = _by_id(hall_audit)
    _, lane = moves["edge:10"]
    # The tractor's front corner (0.6 m ahead of its axle) meets the pillar's west face when the
    # axle is at x = 9.4; checking begins mid-arc at node 1, a quarter arc of 1.2 m before x = 4.2.
    assert lane.contact.vehicle == 0 and lane.contact.kind == "map"
    assert "pillar" in lane.contact.what
    assert lane.contact.s_m == pytest.approx(1.2 * math.pi / 4 + (AUDIT_PILLAR[0] - 0.6 - 4.2), abs=0.03)
    assert AUDIT_PILLAR[0] - 0.05 <= lane.contact.point[0] <= AUDIT_PILLAR[2]
    _, dead = moves["edge:16"]
    # Straight behind node 5 (x = 26) the second trailer's axle is 2 m east, its rear 0.35 m more:
    # past the hall's east wall at x = 28, while the first trailer's rear is still inside.
    assert dead.contact.s_m == 0.0 and dead.contact.vehicle == 2 and "off the map" in dead.contact.what
    _, stub = moves["edge:18"]
    assert stub.limit == "steering" and "1.00 m" in stub.reason and "1.20 m" in stub.reason


def test_drivable_moves_report_clearance_corridor_and_offtracking(hall_audit):
    s = hall_audit.summary()
    assert s["moves"] == 18 and s["drivable"] == 13
    assert s["share_drivable"] == pytest.approx(13 / 18, abs=1e-4)
    assert s["counts"]["edge"] == {"drivable": 6, "blocked": 2, "limit": 1}
    for r in hall_audit.results:
        if r.drivable:
            # The widest body is 0.6 m: no corridor is narrower, and L = D keeps off-tracking small.
            assert r.corridor_width_m >= 0.6 - 1e-6 and 0 <= r.max_offtracking_m < 0.3
            assert r.min_clearance_m > 0
    # Every drivable move keeps off the pillar and the walls, and the lanes run 3 m from the walls.
    assert 0 < s["worst_clearance_m"] <= 3.0


def test_a_hitch_limit_is_reported_where_the_angle_passes_it(hall):
    ref, _ = hall
    stiff = make_train("off_axle", 3, 0.5, 0.5, max_hitch_angle=0.7)
    audit = run_audit(ref, stiff, route_graph_from_doc(audit_graph(), "hall"), NO_PLANNER, serial_runner)
    _, turn = _by_id(audit)["turn:13>14"]
    assert turn.verdict == "limit" and turn.limit == "hitch_angle"
    assert turn.contact.kind == "hitch" and turn.contact.vehicle >= 1
    assert turn.max_hitch_angle_rad > 0.7


def test_the_planner_says_whether_a_failing_move_can_still_be_driven(hall):
    ref, _ = hall
    graph = route_graph_from_doc(audit_graph(), "hall")
    moves = {m.id: m for m in build_moves(graph, benchmark_train())}
    m = load_map_ref_hash(ref)
    options = AuditOptions(fallback_time_s=3.0)
    stub = check_move(MoveTask(ref, m, benchmark_train(), 1.2, moves["edge:18"], options))
    dead = check_move(MoveTask(ref, m, benchmark_train(), 1.2, moves["edge:16"], options))
    assert dead.fallback.status == "start_blocked"
    # From the middle of the stub's corner to node 9, 6 m on: the planner finds its own way.
    assert stub.fallback.status == "solved"
    assert stub.fallback.length_m >= stub.length_m - 0.3 - 1e-6


def load_map_ref_hash(ref):
    from trailerplan.maps.model import MapLimits
    from trailerplan.maps.refs import load_map_ref

    return load_map_ref(ref, MapLimits()).content_hash


def test_the_pool_gives_what_one_process_gives(hall, hall_audit):
    ref, _ = hall
    pooled = run_audit(
        ref, benchmark_train(), route_graph_from_doc(audit_graph(), "hall"), NO_PLANNER, local_runner(2)
    )
    assert pooled.results == hall_audit.results


def test_moves_are_counted_and_capped_before_any_is_built(monkeypatch):
    graph = load_route_graph(route_graph_path("nav2-warehouse"))
    # 368 pairs of an in-edge and an out-edge; 144 double back.
    assert count_moves(graph) == (172, 224, 144)
    assert count_moves(graph, reversals=True) == (172, 368, 0)
    import trailerplan.fleet.audit as audit

    monkeypatch.setattr(audit, "MAX_AUDIT_MOVES", 100)
    with pytest.raises(InvalidRequestError, match="172 edges and 224 turns, over the limit of 100"):
        build_moves(graph, benchmark_train())


@pytest.mark.parametrize(
    "bad", [{"clearance_m": -1}, {"fallback_time_s": 1e9}, {"seed": 0}, {"reversals": 1}]
)
def test_options_have_ranges(bad):
    with pytest.raises(InvalidRequestError):
        AuditOptions(**bad)


def _recheck(truth, train, move, radius):
    """The move re-derived: (problems, first failing tractor s, failing vehicle) over its checked part."""
    poses, s, arcs = fillet_route(move.points, radius, step=0.02)
    if poses is None:
        return ["no room for the arcs"], None, None, arcs
    arc = arcs[move.vertex - 1]
    s0 = 0.5 * (arc[0] + arc[1]) if move.kind == "edge" else arc[0]
    fine = rollout(poses, train, max_step=0.002)
    k0 = int(np.searchsorted(s, s0 - 1e-9))
    part = fine[k0:]
    problems, polys = check_bodies(truth, part, train)
    first = vehicle = None
    if problems:
        hits = truth.overlapping(polys.ravel()).reshape(polys.shape)
        hitch = np.abs(wrap_angle(part[:, :-1, 2] - part[:, 1:, 2])) > train.max_hitch_angles + 1e-9
        bad = hits.any(axis=1) | hitch.any(axis=1)
        k = int(np.argmax(bad))
        first = float(s[k0 + k] - s[k0])
        vehicle = int(np.argmax(hits[k])) if hits[k].any() else int(np.argmax(hitch[k])) + 1
    return problems, first, vehicle, arcs


def test_an_independent_recheck_agrees_on_nav2_warehouse_moves(truths):
    """20 moves called drivable and 10 called blocked or beyond the limits, drawn at random."""
    train = benchmark_train()
    graph = load_route_graph(route_graph_path("nav2-warehouse"))
    moves = list(build_moves(graph, train))
    random.Random(29).shuffle(moves)
    ref = BundledMap("nav2-warehouse")
    grid_map = load_map("nav2-warehouse")
    truth: MapTruth = truths("nav2-warehouse")
    good, bad = [], []
    for move in moves:
        if len(good) >= 20 and len(bad) >= 10:
            break
        r = check_move(MoveTask(ref, grid_map.content_hash, train, 1.2, move, NO_PLANNER))
        if r.drivable and len(good) < 20:
            good.append((move, r))
        elif not r.drivable and len(bad) < 10:
            bad.append((move, r))
    assert len(good) == 20 and len(bad) == 10
    for move, _ in good:
        problems, *_ = _recheck(truth, train, move, 1.2)
        assert problems == [], (move.id, problems)
    kinds = set()
    for move, r in bad:
        problems, first, vehicle, arcs = _recheck(truth, train, move, 1.2)
        assert problems, move.id
        kinds.add(r.limit or r.verdict)
        if r.limit == "steering":
            # The corner named is one of the move's own that has less room than its arc needs.
            tight = [k + 1 for k, (need, room) in enumerate(arcs) if need > room + 1e-9]
            named = [f"({x:.2f}, {y:.2f})" for x, y in (move.points[k] for k in tight if k >= move.vertex)]
            assert any(n in r.reason for n in named), (move.id, r.reason, named)
        else:
            assert first == pytest.approx(r.contact.s_m, abs=0.05), move.id
            assert vehicle == r.contact.vehicle, move.id
    assert kinds >= {"blocked", "steering"}


def test_the_outputs_hold_every_move(tmp_path, hall, hall_audit):
    _, grid_map = hall
    doc = write_audit(hall_audit, tmp_path, grid_map, png=True)
    on_disk = json.loads((tmp_path / "audit.json").read_text())
    assert on_disk == json.loads(json.dumps(doc)) and len(on_disk["moves"]) == 18
    rows = list(csv.DictReader(io.StringIO((tmp_path / "audit.csv").read_text())))
    assert [r["id"] for r in rows] == [m.id for m in hall_audit.moves]
    assert {r["verdict"] for r in rows} == {"drivable", "blocked", "limit"}
    geo = json.loads((tmp_path / "audit.geojson").read_text())
    lines = [f for f in geo["features"] if f["properties"]["feature"] in ("edge", "turn")]
    contacts = [f for f in geo["features"] if f["properties"]["feature"] == "contact"]
    assert len(lines) == 18 and len(contacts) == 3
    assert all("verdict" in f["properties"] and "min_clearance_m" in f["properties"] for f in lines)
    page = (tmp_path / "report.html").read_text()
    assert 'http-equiv="Content-Security-Policy"' in page and "default-src 'none'" in page
    assert "innerHTML" not in page
    assert (tmp_path / "audit.png").read_bytes()[:4] == b"\x89PNG"
    # Failures come worst first: with no planner asked, by id.
    assert doc["summary"]["failures"] == sorted(doc["summary"]["failures"])


@pytest.mark.slow
def test_the_whole_nav2_warehouse_graph_gets_a_verdict_on_two_cores():
    """Issue 29's network: every edge and turn has a verdict (its time is bench/audit.py's)."""
    graph = load_route_graph(route_graph_path("nav2-warehouse"))
    audit = run_audit(BundledMap("nav2-warehouse"), benchmark_train(), graph, NO_PLANNER, workers=2)
    kinds = [m.kind for m in audit.moves]
    assert kinds.count("edge") == 172 and kinds.count("turn") == 224
    assert all(r.verdict in ("drivable", "blocked", "limit") for r in audit.results)
    edges = [r for m, r in zip(audit.moves, audit.results, strict=True) if m.kind == "edge"]
    # With the train entering as its in-edges leave it, more edges pass than the 123 of 172 that
    # pass with it straight behind every start (measured once, the same checks with every entry
    # straight); each edge that still fails either cannot hold the train at its start (a dead
    # end, a row shorter than the train) or turns in with no room for its arc.
    assert sum(r.drivable for r in edges) > 123
    for r in edges:
        if not r.drivable:
            assert r.limit == "steering" or r.contact.s_m == 0.0, r.id


def test_a_dask_cluster_gives_what_one_process_gives(hall, hall_audit):
    from distributed import LocalCluster

    ref, _ = hall
    graph = route_graph_from_doc(audit_graph(), "hall")
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        on_dask = run_audit(ref, benchmark_train(), graph, NO_PLANNER, cluster=cl.scheduler_address)
    assert on_dask.results == hall_audit.results


def test_every_move_has_its_own_id_even_where_the_graph_repeats_edge_ids():
    graph = load_route_graph(route_graph_path("nav2-depot"))  # 6 edge ids given twice
    ids = [m.id for m in build_moves(graph, benchmark_train())]
    assert len(ids) == len(set(ids)) and "edge:10006~2" in ids
