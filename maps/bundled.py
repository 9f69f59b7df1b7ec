"""Maps that ship with the package, and loading a map by name or path."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trailerplan.errors import InvalidMapError, suggest
from trailerplan.maps.layout import layout_from_geojson, load_layout
from trailerplan.maps.model import DEFAULT_LIMITS, GridMap, MapLimits
from trailerplan.maps.ros import load_ros_map

__all__ = ["BUNDLED", "BundledMap", "as_map", "bundled_dir", "load_map", "route_graph_path"]


@dataclass(frozen=True, slots=True)
class BundledMap:
    """A map shipped in ``maps/data/<name>/``."""

    name: str
    file: str
    licence: str
    description: str


BUNDLED: tuple[BundledMap, ...] = (
    BundledMap(
        "nav2-warehouse",
        "warehouse.yaml",
        "LICENSE.navigation2",
        "Nav2 warehouse, 30 x 50 m, racks and 3 m aisles (Apache-2.0)",
    ),
    BundledMap("nav2-depot", "depot.yaml", "LICENSE.navigation2", "Nav2 depot, 30 x 15 m (Apache-2.0)"),
    BundledMap("aws-small-warehouse", "map.yaml", "LICENSE", "AWS RoboMaker small warehouse (MIT-0)"),
    BundledMap(
        "demo-warehouse",
        "layout.geojson",
        "LICENSE",
        "trailerplan's tugger-train demo layout: dock, racks, cross aisles",
    ),
)


def bundled_dir() -> Path:
    """Folder holding the bundled maps."""
    return Path(__file__).resolve().parent / "data"


def _find(name: str) -> BundledMap | None:
    return next((b for b in BUNDLED if b.name == name), None)


def route_graph_path(name: str) -> Path | None:
    """The Nav2 route graph shipped with a bundled map, if any."""
    path = bundled_dir() / name / "graph.geojson"
    return path if path.exists() else None


def load_map(ref: str | Path, limits: MapLimits = DEFAULT_LIMITS) -> GridMap:
    """Load a bundled map by name, or a map file by path (``.yaml``/``.yml`` or ``.geojson``/``.json``).

    Raises:
        InvalidMapError: unknown name, unknown file type, or an invalid file.
    """
    text = str(ref)
    entry = _find(text)
    if entry is not None:
        path = bundled_dir() / entry.name / entry.file
        loaded = (
            load_layout(path, limits, name=entry.name)
            if path.suffix == ".geojson"
            else load_ros_map(path, limits, name=entry.name)
        )
        return _rename_source(loaded, f"bundled:{entry.name}")
    path = Path(text)
    suffix = path.suffix.lower()
    if suffix in (".yaml", ".yml"):
        return load_ros_map(path, limits)
    if suffix in (".geojson", ".json"):
        return load_layout(path, limits)
    if not path.exists():
        raise InvalidMapError(
            f"no bundled map or file of that name{suggest(text, (b.name for b in BUNDLED))}", source=text
        )
    raise InvalidMapError(
        "unknown map type: expected a map_server .yaml or a GeoJSON .geojson/.json", source=text
    )


def _rename_source(m: GridMap, source: str) -> GridMap:
    from dataclasses import replace

    return replace(m, source=source)


def as_map(source: str | Path | Mapping[str, Any] | GridMap, limits: MapLimits = DEFAULT_LIMITS) -> GridMap:
    """A map from a :class:`GridMap`, a bundled name, a map file, or a GeoJSON layout mapping.

    The one reading of "a map" that the Python API, the :class:`~trailerplan.planner.planner.Planner`
    and the CLI share.

    Raises:
        InvalidMapError: an unknown name, an unreadable or invalid file, or a map over ``limits``.
    """
    if isinstance(source, GridMap):
        return source
    if isinstance(source, Mapping):
        return layout_from_geojson(dict(source), limits)
    return load_map(source, limits)
