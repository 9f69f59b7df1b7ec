"""JSON shapes of maps shared by the CLI and the HTTP service (plans: :mod:`trailerplan.planner.document`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from trailerplan.maps.geometry import MapGeometry
    from trailerplan.maps.model import GridMap

__all__ = ["map_summary"]


def map_summary(m: GridMap, geometry: MapGeometry | None = None) -> dict[str, Any]:
    """``{"name", "source", "resolution_m", "bounds", "extent"}``, plus size and obstacle count with geometry.

    ``bounds`` hold the free floor; ``extent`` the whole raster (what the map image covers).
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
    return doc
