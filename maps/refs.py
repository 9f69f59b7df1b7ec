"""Typed references to the map a job plans on, and how a worker loads each.

A job names its map by reference, not by the loaded map, so that it stays
small to send to a worker process or a Dask cluster, and so that a worker's
geometry cache can key on it. Plan documents keep the reference (without a
stored map's files) under ``inputs.map.ref``, which :func:`ref_from_dict`
reads back, e.g. to draw a stored plan.
"""

from __future__ import annotations

import base64
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from trailerplan.maps.bundled import load_map
from trailerplan.maps.layout import layout_from_bytes, layout_from_geojson
from trailerplan.maps.model import GridMap, MapLimits
from trailerplan.maps.ros import ros_map_from_bytes

__all__ = [
    "BundledMap",
    "InlineLayout",
    "MapFile",
    "MapRef",
    "StoredMap",
    "load_map_ref",
    "ref_from_dict",
    "ref_to_dict",
]


@dataclass(frozen=True, slots=True)
class BundledMap:
    """One of the maps shipped with the package, by name."""

    name: str


@dataclass(frozen=True, slots=True)
class MapFile:
    """A map file on the planning machine (a fleet file's map)."""

    path: str


@dataclass(frozen=True, slots=True)
class InlineLayout:
    """A GeoJSON layout sent with the request itself."""

    doc: Mapping[str, Any]
    name: str = "inline"


@dataclass(frozen=True, slots=True)
class StoredMap:
    """A map in the service's database, with its files (``map.yaml`` + image, or ``layout.geojson``)."""

    ident: str
    kind: str
    name: str
    files: Mapping[str, str] = field(repr=False)

    @property
    def source(self) -> str:
        """``stored:ID``."""
        return f"stored:{self.ident}"


MapRef = BundledMap | MapFile | InlineLayout | StoredMap


def load_map_ref(ref: MapRef, limits: MapLimits) -> GridMap:
    """Load the map a reference names.

    Raises:
        InvalidMapError: the map is invalid or over ``limits``.
    """
    if isinstance(ref, BundledMap):
        return load_map(ref.name, limits)
    if isinstance(ref, MapFile):
        return load_map(ref.path, limits)
    if isinstance(ref, InlineLayout):
        return layout_from_geojson(dict(ref.doc), limits, name=ref.name, source="inline")
    if ref.kind == "geojson":
        return layout_from_bytes(ref.files["layout.geojson"], limits, name=ref.name, source=ref.source)
    m = ros_map_from_bytes(
        ref.files["map.yaml"].encode(), _stored_image(ref.files), limits, name=ref.name, source=ref.source
    )
    from trailerplan.maps.zones import MapRules

    rules = MapRules.from_files(ref.files)
    return m if rules is None else rules.apply(m, limits)


def _stored_image(files: Mapping[str, str]) -> Callable[[str], bytes]:
    """The image reader of a stored map_server map: its one image, whatever the YAML calls it."""
    images = [data for fname, data in files.items() if fname != "map.yaml" and not fname.startswith("rules/")]

    def read(_: str) -> bytes:
        if len(images) != 1:
            raise FileNotFoundError(2, "a stored map has exactly one image")
        return base64.b64decode(images[0])

    return read


def ref_to_dict(ref: MapRef) -> dict[str, Any]:
    """The reference as JSON for a plan's ``inputs.map.ref`` (a stored map's files left out)."""
    if isinstance(ref, BundledMap):
        return {"bundled": ref.name}
    if isinstance(ref, MapFile):
        return {"path": ref.path}
    if isinstance(ref, InlineLayout):
        return {"geojson": dict(ref.doc), "name": ref.name, "source": "inline"}
    return {"stored": ref.ident, "kind": ref.kind, "name": ref.name, "source": ref.source}


def ref_from_dict(doc: Mapping[str, Any], stored: Callable[[str], StoredMap]) -> MapRef:
    """Read back what :func:`ref_to_dict` wrote; ``stored(ident)`` fetches a stored map's files.

    Plans stored before references were typed name a stored map only by
    ``source: stored:ID``; they read back too.
    """
    if "bundled" in doc:
        return BundledMap(str(doc["bundled"]))
    if "path" in doc:
        return MapFile(str(doc["path"]))
    if "geojson" in doc:
        return InlineLayout(doc["geojson"], str(doc.get("name", "inline")))
    ident = doc.get("stored") or str(doc.get("source", "")).removeprefix("stored:")
    return stored(str(ident))
