import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from trailerplan.errors import InvalidMapError
from trailerplan.maps.bundled import BUNDLED, bundled_dir, load_map
from trailerplan.maps.geometry import GeometryCache, merge_rectangles
from trailerplan.maps.layout import layout_from_geojson, load_layout
from trailerplan.maps.model import MapLimits
from trailerplan.maps.ros import load_ros_map

WAREHOUSE = bundled_dir() / "nav2-warehouse"


@pytest.mark.parametrize("entry", BUNDLED, ids=lambda b: b.name)
def test_bundled_maps_load_with_licences(entry):
    m = load_map(entry.name)
    assert (bundled_dir() / entry.name / entry.licence).read_text().strip()
    assert 0.01 < m.blocked.mean() < 0.9
    xmin, ymin, xmax, ymax = m.bounds
    assert xmax - xmin > 10 and ymax - ymin > 10
    assert m.source == f"bundled:{entry.name}"


def test_ros_reading_matches_map_server_rules(tmp_path):
    m = load_map("nav2-warehouse")
    assert m.shape == (1674, 1006)
    assert m.extent[:2] == (-15.1, -25.0)
    # Row 0 is the image's bottom row: a pixel at image row r maps to raster row H-1-r.
    from PIL import Image

    px = np.asarray(Image.open(WAREHOUSE / "warehouse.pgm"))
    free = (1 - px / 255.0) < 0.1
    np.testing.assert_array_equal(m.blocked, ~free[::-1])


def _copy_warehouse(tmp_path, **yaml_overrides):
    shutil.copy(WAREHOUSE / "warehouse.pgm", tmp_path / "warehouse.pgm")
    doc = {
        "image": "warehouse.pgm",
        "mode": "trinary",
        "resolution": 0.03,
        "origin": [-15.1, -25, 0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.1,
    }
    doc.update(yaml_overrides)
    doc = {k: v for k, v in doc.items() if v is not None}
    path = tmp_path / "map.yaml"
    path.write_text(json.dumps(doc))  # JSON is YAML
    return path


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"resolution": 0}, "resolution: must lie in [0.001, 10.0] m"),
        ({"resolution": -0.05}, "resolution: must lie in [0.001, 10.0] m"),
        ({"free_thresh": 0.7}, "thresholds out of order"),
        ({"image": "missing.pgm"}, "image missing.pgm cannot be read"),
        ({"image": None}, "image: is required"),
        ({"origin": [0, 0]}, "origin: must be [x, y, yaw]"),
        ({"mode": "raw"}, "mode: must be trinary or scale"),
        ({"colour": "red"}, "unknown key 'colour'"),
    ],
)
def test_bad_ros_maps_name_file_and_problem(tmp_path, overrides, message):
    path = _copy_warehouse(tmp_path, **overrides)
    with pytest.raises(InvalidMapError) as info:
        load_ros_map(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)


def test_truncated_pgm(tmp_path):
    path = _copy_warehouse(tmp_path)
    data = (tmp_path / "warehouse.pgm").read_bytes()
    (tmp_path / "warehouse.pgm").write_bytes(data[: len(data) // 2])
    with pytest.raises(InvalidMapError, match="image warehouse.pgm is truncated"):
        load_ros_map(path)


def test_map_over_size_limit(tmp_path):
    with pytest.raises(InvalidMapError, match="over the limit of 1000000"):
        load_ros_map(_copy_warehouse(tmp_path), MapLimits(max_cells=1_000_000))


def test_unknown_map_name():
    with pytest.raises(InvalidMapError, match="no bundled map or file of that name"):
        load_map("nav3-warehouse")


def square(x0, y0, s, close=True):
    ring = [[x0, y0], [x0 + s, y0], [x0 + s, y0 + s], [x0, y0 + s]]
    return [ring + ([ring[0]] if close else [])]


def fc(*geoms, roles=None):
    roles = roles or ["obstacle"] * len(geoms)
    feats = [
        {"type": "Feature", "properties": {"role": r}, "geometry": g}
        for g, r in zip(geoms, roles, strict=True)
    ]
    return {"type": "FeatureCollection", "features": feats}


POLY = {"type": "Polygon", "coordinates": square(0, 0, 2)}


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"type": "Feature"}, "must be a GeoJSON FeatureCollection"),
        (fc({"type": "Polygon", "coordinates": square(0, 0, 1, close=False)}), "ring is not closed"),
        (fc({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [0, 0]]]}), "ring has 3 points"),
        (
            fc({"type": "Polygon", "coordinates": [[[0, 0], [2, 2], [2, 0], [0, 2], [0, 0]]]}),
            "features[0].geometry: polygon is invalid (Self-intersection",
        ),
        (
            fc({"type": "Polygon", "coordinates": [[[0, 0], [1, 0], [1, float("nan")], [0, 0]]]}),
            "must be finite and within",
        ),
        (fc({"type": "LineString", "coordinates": [[0, 0], [1, 1]]}), "must be a Polygon or MultiPolygon"),
        (fc(POLY, roles=["wall"]), "features[0].properties.role: role must be one of"),
        (fc(POLY, POLY, roles=["boundary", "boundary"]), "a second boundary feature"),
        ({"type": "FeatureCollection", "features": []}, "has no polygon features"),
    ],
)
def test_bad_layouts(doc, message):
    with pytest.raises(InvalidMapError) as info:
        layout_from_geojson(doc, source="layout.geojson")
    assert message in str(info.value)
    assert str(info.value).startswith("layout.geojson")


def test_malformed_json_file(tmp_path):
    p = tmp_path / "l.geojson"
    p.write_text('{"type": "FeatureCollection", "features": [')
    with pytest.raises(InvalidMapError, match=r"l.geojson: is not valid JSON"):
        load_layout(p)


def test_layout_limits():
    doc = fc(*[{"type": "Polygon", "coordinates": square(3 * i, 0, 1)} for i in range(5)])
    with pytest.raises(InvalidMapError, match="5 features, over the limit of 4"):
        layout_from_geojson(doc, MapLimits(max_features=4))
    with pytest.raises(InvalidMapError, match="cells"):
        layout_from_geojson(doc, MapLimits(max_cells=1000))


def test_layout_raster_brackets_the_polygons():
    doc = fc(
        {"type": "Polygon", "coordinates": [[[1.01, 1.01], [3.33, 1.2], [2.1, 2.9], [1.01, 1.01]]]},
        {"type": "Polygon", "coordinates": square(0, 0, 8)},
        roles=["obstacle", "boundary"],
    )
    m = layout_from_geojson(doc)
    assert m.blocked_inner.sum() < m.blocked.sum()
    assert not (m.blocked_inner & ~m.blocked).any()
    # Cell containing an interior point is blocked in both; a far cell in neither.
    assert m.is_blocked(np.array([[2.0, 1.8]]))[0]
    assert not m.is_blocked(np.array([[6.0, 6.0]]))[0]


def test_rectangles_cover_blocked_cells_exactly():
    rng = np.random.default_rng(1)
    blocked = rng.random((60, 80)) < 0.3
    blocked[10:30, 5:50] = True
    rects = merge_rectangles(blocked)
    cover = np.zeros_like(blocked, dtype=int)
    for r0, c0, r1, c1 in rects:
        cover[r0:r1, c0:c1] += 1
    np.testing.assert_array_equal(cover, blocked.astype(int))  # exact, no overlaps
    assert len(rects) < blocked.sum() / 2


def test_geometry_cache_by_content_hash(tmp_path):
    cache = GeometryCache(capacity=2)
    a = load_map("nav2-depot")
    assert cache.get(a) is cache.get(load_map("nav2-depot"))
    assert len(cache) == 1
    p = Path(tmp_path / "l.geojson")
    p.write_text(json.dumps(fc(POLY)))
    cache.get(load_layout(p))
    assert len(cache) == 2


def _boundary(x0, y0, x1, y1):
    ring = [[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]]
    return fc({"type": "Polygon", "coordinates": [ring]}, roles=["boundary"])


def test_a_layout_in_degrees_is_refused_with_a_hint():
    # A 60 m x 45 m hall near Munich as a GIS tool writes it: longitude/latitude degrees.
    lonlat = _boundary(11.5750, 48.1370, 11.5758, 48.1374)
    with pytest.raises(InvalidMapError) as info:
        layout_from_geojson(lonlat, source="hall.geojson")
    assert "layout spans only 0.0008 x 0.0004 m" in str(info.value)
    assert "longitude/latitude degrees" in str(info.value)
    # Obstacles alone, in degrees: as small, and refused too.
    pillar = {"type": "Polygon", "coordinates": square(11.575, 48.137, 0.0001)}
    with pytest.raises(InvalidMapError, match="longitude/latitude"):
        layout_from_geojson(fc(pillar))
    # The same hall in metres, and a lone 0.5 m pillar in metres, are maps.
    assert layout_from_geojson(_boundary(0, 0, 60, 45)).blocked.shape == (900, 1200)
    layout_from_geojson(fc({"type": "Polygon", "coordinates": square(3, 3, 0.5)}))


def test_a_layout_in_millimetres_is_told_its_size_in_metres():
    with pytest.raises(InvalidMapError) as info:
        layout_from_geojson(_boundary(0, 0, 600_000, 400_000), source="hall.geojson")
    message = str(info.value)
    assert "(600000 x 400000 m), over the limit" in message
    assert "if these were millimetres, the layout is 600 x 400 m" in message
    # A layout just over the limit in metres gets its size, but no millimetre guess.
    with pytest.raises(InvalidMapError) as info:
        layout_from_geojson(_boundary(0, 0, 600, 400))
    assert "(600 x 400 m)" in str(info.value) and "millimetres" not in str(info.value)
