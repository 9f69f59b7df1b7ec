"""PNG pictures and the viewer's map image: readable, and true to the map.

Colours are found in the decoded pixels; where they should be is worked out
here from the map's own cells and the plan's own poses.
"""

from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from tests.scenes import WALLED_GOAL, WALLED_ROOM, WALLED_START, make_train
from trailerplan import load_map, plan
from trailerplan.maps.classes import CLASS_NAMES, KEEPOUT, OBSTACLE, UNKNOWN, cell_classes
from trailerplan.maps.layout import layout_from_geojson
from trailerplan.render import plot
from trailerplan.render.mapimage import MAP_COLOURS, map_png

STATIC = Path(plot.__file__).resolve().parent / "static"


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])


def _share(img: np.ndarray, colour: np.ndarray, tol: int = 10) -> float:
    return float((np.abs(img[..., :3].astype(int) - colour).max(axis=-1) <= tol).mean())


def _decode(raw: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(raw)) as im:
        return np.asarray(im.convert("RGB"))


def test_map_image_has_one_pixel_per_cell_in_class_colours_north_up():
    m = load_map("demo-warehouse")
    img = _decode(map_png(m))
    classes = cell_classes(m)
    assert img.shape[:2] == m.shape
    # Row 0 of the picture is the map's top edge.
    expected = np.asarray(MAP_COLOURS)[classes[::-1]]
    assert (img == expected).all()
    # The demo layout's keepout zones are there, and told apart from racks.
    assert (classes == KEEPOUT).any() and (classes == OBSTACLE).any()


def test_unknown_cells_of_a_scan_are_their_own_class():
    m = load_map("nav2-warehouse")
    classes = cell_classes(m)
    assert m.unknown is not None
    # Unknown is exactly the scan's cells between map_server's two thresholds.
    folder = Path(__file__).resolve().parents[2] / "maps" / "data" / "nav2-warehouse"
    meta = yaml.safe_load((folder / "warehouse.yaml").read_text())
    with Image.open(folder / meta["image"]) as im:
        grey = np.asarray(im.convert("L"))[::-1]
    p = 1 - grey / 255.0
    between = (p >= meta["free_thresh"]) & (p <= meta["occupied_thresh"])
    assert between.any()
    assert ((classes == UNKNOWN) == between).all()
    assert {CLASS_NAMES[k] for k in np.unique(classes)} == {"free", "obstacle", "unknown"}


def test_big_maps_are_shrunk_without_losing_walls():
    from trailerplan.render.mapimage import MAX_IMAGE_SIDE, _shrink

    classes = np.zeros((10, 9), dtype=np.uint8)
    classes[3, 4] = OBSTACLE  # one wall cell
    classes[8, 0] = UNKNOWN
    small = _shrink(classes, 3)
    assert small.shape == (4, 3)
    assert small[1, 1] == OBSTACLE and small[2, 0] == UNKNOWN and small[0, 0] == 0
    assert MAX_IMAGE_SIDE >= 2048


def test_viewer_palette_matches_the_map_image():
    js = (STATIC / "draw.js").read_text()
    block = js[js.index("MAP_CLASSES = [") : js.index("];", js.index("MAP_CLASSES = ["))]
    pairs = re.findall(r'\["(\w+)", "#([0-9a-f]{6})"\]', block)
    assert [n for n, _ in pairs] == list(CLASS_NAMES)
    assert [tuple(int(c[i : i + 2], 16) for i in (0, 2, 4)) for _, c in pairs] == list(MAP_COLOURS)
    vehicles = re.search(r"VEHICLE_COLOURS = \[([^\]]*)\]", js).group(1)
    assert re.findall(r'"(#[0-9a-f]{6})"', vehicles) == list(plot.VEHICLE_COLOURS)


@pytest.fixture(scope="module")
def demo_plan():
    m = load_map("demo-warehouse")
    train = make_train("off_axle", 3)
    return m, plan(m, train, start=(6.0, 4.0, 0.0), goal=(19.75, 19.5, np.pi / 2), seed=1)


def test_plan_png_is_zoomed_legible_and_marks_start_goal_and_corridor(tmp_path, demo_plan):
    m, p = demo_plan
    assert p.status == "solved"
    out = tmp_path / "plan.png"
    plot.render_plan(m, p, out, title="dock-run")
    img = np.asarray(Image.open(out).convert("RGB"))
    # 40 px per metre of view: the view spans the plan plus 4 m each side (within the map).
    x0, _, x1, _ = m.extent
    bx0, _, bx1, _ = p.swept.bounds
    width_m = min(x1, bx1 + 4) - max(x0, bx0 - 4)
    assert img.shape[1] >= 0.9 * plot.PLAN_PX_PER_M * width_m
    for colour in (plot.START_COLOUR, plot.GOAL_COLOUR, plot.PATH_COLOUR):
        assert _share(img, _rgb(colour), tol=12) > 1e-4, colour
    assert _share(img, np.asarray(MAP_COLOURS[KEEPOUT]), tol=4) > 1e-3  # the dock's keepout strip


def test_no_path_png_still_shows_start_and_goal(tmp_path):
    m = layout_from_geojson(WALLED_ROOM)
    p = plan(m, make_train("off_axle", 2), start=WALLED_START, goal=WALLED_GOAL, seed=1, time_limit=1.0)
    assert p.status == "no_path"
    out = tmp_path / "none.png"
    plot.render_plan(m, p, out)
    img = np.asarray(Image.open(out).convert("RGB"))
    assert _share(img, _rgb(plot.START_COLOUR), tol=12) > 1e-4
    assert _share(img, _rgb(plot.GOAL_COLOUR), tol=12) > 1e-4


def test_the_speed_picture_shades_where_a_zone_held_the_train(tmp_path):
    from tests.planner.test_traffic import GOAL, SLOW, START, _layout
    from tests.scenes import make_train
    from trailerplan.planner.planner import Planner
    from trailerplan.render.plot import render_speed

    orange = np.array([0xD9, 0x7B, 0x00])
    counts = {}
    for name, extra in (("free", ()), ("slow", (SLOW,))):
        plan = Planner(_layout(*extra), make_train("off_axle", n=2), seed=2, time_limit=10).plan(START, GOAL)
        render_speed(plan, tmp_path / f"{name}.png")
        with Image.open(tmp_path / f"{name}.png") as img:
            px = np.asarray(img.convert("RGB")).astype(int)
        # The limit's dashed line is drawn in the zone colour itself; the shading is a pale tint of it.
        counts[name] = int((np.abs(px - orange).max(axis=2) <= 30).sum())
    assert counts["free"] == 0 and counts["slow"] > 100


def _obstacle_pixels(path: Path) -> int:
    img = np.asarray(Image.open(path).convert("RGB")).astype(int)
    return int((np.abs(img - np.asarray(MAP_COLOURS[OBSTACLE])).max(axis=-1) <= 2).sum())


def test_a_footprint_round_a_rack_leaves_the_rack_visible(tmp_path, demo_plan):
    import dataclasses

    import shapely

    m, p = demo_plan
    # A footprint that loops round column 1 (9.8..10.2, 3.0..3.4), 0.3 m clear of it:
    # the column is the footprint's hole, and must be drawn as it is on the bare map.
    column = next(g for name, _, g in m.features if name == "column 1")
    ring = shapely.difference(column.buffer(1.0), column.buffer(0.3))
    assert len(ring.interiors) == 1 and not ring.intersects(column)
    looped = dataclasses.replace(p, footprints=(ring, *p.footprints[1:]))
    bare = dataclasses.replace(p, footprints=(shapely.Polygon(), *p.footprints[1:]))
    plot.render_plan(m, looped, tmp_path / "looped.png")
    plot.render_plan(m, bare, tmp_path / "bare.png")
    # Same view (the swept union is unchanged), so the racks' pixels are the same count;
    # filled over the hole, the column's 16 x 16 pixels (40 px/m) lose their colour.
    drawn, expected = _obstacle_pixels(tmp_path / "looped.png"), _obstacle_pixels(tmp_path / "bare.png")
    assert abs(drawn - expected) <= 20, (drawn, expected)
