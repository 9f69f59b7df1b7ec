"""JSON shapes shared by the CLI and the HTTP service (one place, both adapters)."""

from __future__ import annotations

from typing import Any

from trailerplan.maps.geometry import MapGeometry
from trailerplan.maps.model import GridMap

__all__ = ["footprints_geojson", "map_summary", "plan_from_dict", "plan_to_dict", "read_json_file"]


def read_json_file(path: Any) -> Any:
    """Parse a JSON file, or raise an ``InvalidRequestError`` naming the file and the problem."""
    import json
    from pathlib import Path

    from trailerplan.kinematics.errors import InvalidRequestError

    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidRequestError(f"cannot read file ({exc.strerror})", source=str(path)) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InvalidRequestError(f"is not valid JSON ({exc})", source=str(path)) from None


def map_summary(m: GridMap, geometry: MapGeometry | None = None) -> dict[str, Any]:
    """``{"name", "source", "resolution_m", "bounds"}``, plus size and obstacle count with geometry."""
    doc: dict[str, Any] = {
        "name": m.name,
        "source": m.source,
        "kind": m.kind,
        "resolution_m": m.resolution,
        "bounds": [round(float(v), 6) for v in m.bounds],
    }
    if geometry is not None:
        h, w = m.shape
        doc["size_cells"] = {"width": w, "height": h}
        doc["obstacle_count"] = geometry.obstacle_count
        doc["obstacle_shapes"] = "rectangles" if geometry.boxes is not None else "triangles"
        if m.kind == "geojson":
            doc["feature_count"] = m.feature_count
    return doc


def _round(a: Any, digits: int = 4) -> Any:
    import numpy as np

    return np.round(np.asarray(a, dtype=float), digits).tolist()


def footprints_geojson(plan: Any) -> dict[str, Any]:
    """GeoJSON FeatureCollection: each vehicle's swept polygon, then their union."""
    import shapely
    import shapely.geometry

    names = ["tractor"] + [f"trailer {i}" for i in range(1, plan.train.n_vehicles)]

    def rounded(geom: Any) -> dict[str, Any]:
        # Grown by the rounding first, so the served polygon still holds every body.
        return dict(shapely.geometry.mapping(shapely.set_precision(shapely.buffer(geom, 2e-4), 1e-4)))

    feats = []
    for v, geom in enumerate(plan.footprints):
        feats.append(
            {
                "type": "Feature",
                "properties": {"vehicle": v, "name": names[v], "area_m2": round(geom.area, 4)},
                "geometry": rounded(geom),
            }
        )
    if plan.footprints:
        feats.append(
            {
                "type": "Feature",
                "properties": {"vehicle": "all", "name": "train", "area_m2": round(plan.swept.area, 4)},
                "geometry": rounded(plan.swept),
            }
        )
    return {"type": "FeatureCollection", "features": feats}


def plan_to_dict(plan: Any) -> dict[str, Any]:
    """The plan JSON the CLI writes and the service returns (DESIGN §2)."""
    doc: dict[str, Any] = {
        "status": plan.status,
        "poses": _round(plan.poses, 5),
        "s": _round(plan.s, 5),
        "footprints": footprints_geojson(plan),
        "corridor": {
            "s": _round(plan.s, 4),
            "left_m": _round(plan.corridor_left),
            "right_m": _round(plan.corridor_right),
        },
        "metrics": plan.metrics,
        "inputs": plan.inputs,
    }
    if plan.reason:
        doc["reason"] = plan.reason
    return doc


def plan_from_dict(doc: dict[str, Any]) -> Any:
    """Rebuild a :class:`trailerplan.planner.plan.Plan` from its JSON (for drawing a stored plan)."""
    import numpy as np
    import shapely
    import shapely.geometry

    from trailerplan.kinematics.train import train_from_mapping
    from trailerplan.planner.plan import Plan

    train = train_from_mapping(doc["inputs"]["train"])
    feats = doc["footprints"]["features"]
    per_vehicle = tuple(
        shapely.geometry.shape(f["geometry"]) for f in feats if f["properties"]["vehicle"] != "all"
    )
    union = [shapely.geometry.shape(f["geometry"]) for f in feats if f["properties"]["vehicle"] == "all"]
    poses = np.asarray(doc["poses"], dtype=float).reshape(-1, train.n_vehicles, 3)
    return Plan(
        status=doc["status"],
        poses=poses,
        s=np.asarray(doc["s"], dtype=float),
        train=train,
        footprints=per_vehicle,
        swept=union[0] if union else shapely.Polygon(),
        metrics=doc.get("metrics", {}),
        inputs=doc.get("inputs", {}),
        reason=doc.get("reason", ""),
    )
