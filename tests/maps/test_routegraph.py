"""Nav2 route graphs: the bundled one reads as drawn, and bad input is refused naming its feature."""

from __future__ import annotations

import json
import re

import pytest

from tests.scenes import audit_graph
from trailerplan.errors import InvalidRequestError
from trailerplan.maps.bundled import route_graph_path
from trailerplan.maps.routegraph import (
    MAX_GRAPH_EDGES,
    load_route_graph,
    route_graph_from_bytes,
    route_graph_from_doc,
)


def test_the_bundled_warehouse_graph_is_the_shared_one_and_reads_node_to_node():
    path = route_graph_path("nav2-warehouse")
    shared = path.parents[4] / "shared" / "maps" / "nav2" / "warehouse_graph.geojson"
    if shared.exists():  # beside a checkout: the bundled copy is that file, byte for byte
        assert shared.read_bytes() == path.read_bytes()
    assert (path.parent / "LICENSE.navigation2").exists()
    graph = load_route_graph(path)
    raw = json.loads(path.read_text())["features"]
    assert len(graph.nodes) == sum(f["geometry"]["type"] == "Point" for f in raw) == 96
    assert len(graph.edges) == sum(f["geometry"]["type"] == "LineString" for f in raw) == 172
    nodes = graph.node_index()
    for e in graph.edges:
        assert e.points[0] == (nodes[e.start].x, nodes[e.start].y)
        assert e.points[-1] == (nodes[e.end].x, nodes[e.end].y)
    # 18 edges near (1.6, 13.5) are drawn away from their nodes; each is named, none refused.
    assert len(graph.warnings) == 18
    assert "features[214] (edge 10118)" in graph.warnings[0] and "6.50 m" in graph.warnings[0]


def _refused(doc, match):
    with pytest.raises(InvalidRequestError, match=re.escape(match)) as info:
        route_graph_from_doc(doc, "g.geojson")
    return info.value


def test_an_edge_to_a_missing_node_is_refused_naming_the_feature():
    doc = audit_graph()
    doc["features"][8]["properties"]["endid"] = 77  # features 0-7 are the nodes, 8 is edge 10
    err = _refused(doc, "edge 10 ends at node 77, which the graph does not have")
    assert err.field == "features[8].properties.endid" and err.source == "g.geojson"


@pytest.mark.parametrize("value", [float("nan"), float("inf"), 1e7, "3", True, None])
def test_non_finite_or_wild_coordinates_are_refused_naming_the_feature(value):
    doc = audit_graph()
    doc["features"][2]["geometry"]["coordinates"] = [value, 1.0]
    err = _refused(doc, "must be finite numbers")
    assert err.field == "features[2].geometry.coordinates"
    doc = audit_graph()
    doc["features"][10]["geometry"]["coordinates"][1] = [2.0, value]
    err = _refused(doc, "must be finite numbers")
    assert err.field == "features[10].geometry.coordinates[1]"


def test_nan_spelled_in_the_json_text_is_refused_too():
    text = json.dumps(audit_graph()).replace("[20, 3]", "[NaN, 3]", 1)
    with pytest.raises(InvalidRequestError, match="must be finite numbers") as info:
        route_graph_from_bytes(text.encode(), "g.geojson")
    assert info.value.field.startswith("features[")


def test_more_than_20000_edges_is_refused_before_any_is_read():
    node = {"type": "Feature", "properties": {"id": 0}, "geometry": {"type": "Point", "coordinates": [0, 0]}}
    # The edges are all wrong (no nodes, no ids): refused on the count, before any is looked at.
    edge = {"type": "Feature", "properties": {}, "geometry": {"type": "LineString", "coordinates": []}}
    doc = {"type": "FeatureCollection", "features": [node] + [edge] * (MAX_GRAPH_EDGES + 1)}
    err = _refused(doc, f"has {MAX_GRAPH_EDGES + 1} edges, over the limit of {MAX_GRAPH_EDGES}")
    assert err.field == "features"


@pytest.mark.parametrize(
    ("change", "field", "match"),
    [
        (
            lambda f: f[8]["properties"].pop("startid"),
            "features[8].properties.startid",
            "must be an integer id",
        ),
        (
            lambda f: f[1]["properties"].update(id=1),  # two nodes with one id
            "features[1].properties.id",
            "already used by features[0]",
        ),
        (lambda f: f[8]["properties"].update(endid=1), "features[8].properties", "starts and ends at node 1"),
        (lambda f: f[8]["geometry"].update(coordinates=[[3, 3]]), "features[8].geometry.coordinates", "two"),
        (
            lambda f: f.__setitem__(8, {**f[8], "properties": []}),
            "features[8].properties",
            "must be an object",
        ),
    ],
)
def test_malformed_edges_are_refused_naming_the_field(change, field, match):
    doc = audit_graph()
    change(doc["features"])
    assert _refused(doc, match).field == field


def test_coincident_nodes_make_an_edge_of_no_length():
    doc = audit_graph(nodes={1: (3, 3), 2: (3, 3)}, edges={10: (1, 2)})
    assert _refused(doc, "edge 10 has no length").field == "features[2].geometry"


def test_a_one_part_multilinestring_edge_and_other_features_are_read():
    doc = audit_graph()
    f = doc["features"][8]
    f["geometry"] = {"type": "MultiLineString", "coordinates": [f["geometry"]["coordinates"]]}
    doc["features"].append({"type": "Feature", "properties": {"name": "dock"}, "geometry": None})
    graph = route_graph_from_doc(doc, "g.geojson")
    assert len(graph.edges) == 9 and graph.edges[0].points == ((3.0, 3.0), (20.0, 3.0))
    assert not graph.warnings


def test_a_repeated_edge_id_is_kept_under_a_name_of_its_own_with_a_warning():
    # Nav2's own depot graph gives 6 ids to two edges each; two nodes may not share one.
    doc = audit_graph()
    doc["features"][9]["properties"]["id"] = 10
    graph = route_graph_from_doc(doc, "g.geojson")
    assert [e.label for e in graph.edges[:2]] == ["10", "10~2"] and graph.edges[1].id == 10
    assert graph.warnings == ("features[9] (edge 10): id 10 is already used by features[8]; named 10~2",)
    depot = load_route_graph(route_graph_path("nav2-depot"))
    assert sum("named" in w for w in depot.warnings) == 6
