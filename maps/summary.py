"""JSON shapes of maps shared by the CLI and the HTTP service (plans: :mod:`trailerplan.planner.document`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from trailerplan.maps.geometry import MapGeometry
    from trailerplan.maps.model import GridMap

__all__ = ["MAX_LABELS", "map_labels", "map_summary"]


def map_summary(m: GridMap, geometry: MapGeometry | None = None, labels: bool = False) -> dict[str, Any]:
    """``{"name", "source", "resolution_m", "bounds", "extent"}``, plus size and obstacle count with geometry.

    ``bounds`` hold the free floor; ``extent`` the whole raster (what the map image covers).
    With ``labels``, a layout's named racks and zones too (:func:`map_labels`, for the viewer).
    """
    doc: dict[str, Any] = {
        "name": m.name,
        "source": m.source,
        "kind": m.kind,
        "resolution_m": m.resolution,
        "bounds": [round(float(v), 6) for v in m.bounds],
        "extent": [round(float(v), 6) for v in m.extent],
    }
    if geometry is not None:
        h, w = m.shape
        doc["size_cells"] = {"width": w, "height": h}
        doc["obstacle_count"] = geometry.obstacle_count
        doc["obstacle_shapes"] = "rectangles" if geometry.boxes is not None else "triangles"
        if m.kind == "geojson":
            doc["feature_count"] = m.feature_count
    if labels and m.features:
        doc["labels"] = map_labels(m)
    return doc


# Most labels a map's summary carries (a layout may have thousands of features).
MAX_LABELS = 500


def map_labels(m: GridMap) -> list[dict[str, Any]]:
    """The named racks and zones of a layout, each at a point inside its shape, for the viewer.

    Features without a name or id of their own (labelled ``features[i]``) and the
    boundary are left out.
    """
    out: list[dict[str, Any]] = []
    for name, role, geom in m.features:
        if role == "boundary" or name.startswith("features[") or geom.is_empty:
            continue
        point = geom.representative_point()
        out.append({"name": name, "role": role, "x": round(point.x, 3), "y": round(point.y, 3)})
        if len(out) == MAX_LABELS:
            break
    return out
