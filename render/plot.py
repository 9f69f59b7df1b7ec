"""Optional pictures of maps, simulations and plans (needs matplotlib).

matplotlib is imported inside the functions so that nothing else pays for it
and the rest of the package works without it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.train import Train

__all__ = ["render_map", "render_plan", "render_simulation", "render_speed"]


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise InvalidRequestError(
            "drawing needs matplotlib: pip install 'trailerplan[plot]'", field="png"
        ) from None
    return plt


# Tractor first, then trailers; the viewer (static/draw.js) uses the same colours.
VEHICLE_COLOURS = (
    "#d62728",
    "#1f77b4",
    "#2ca02c",
    "#9467bd",
    "#ff7f0e",
    "#17becf",
    "#8c564b",
    "#e377c2",
    "#7a7a00",
    "#4b4b4b",
)
MISSION_COLOURS = (
    "#e6194b",
    "#3cb44b",
    "#4363d8",
    "#f58231",
    "#911eb4",
    "#0f9fbf",
    "#f032e6",
    "#9a6324",
    "#469990",
    "#800000",
    "#808000",
    "#000075",
    "#2f4f4f",
    "#b8860b",
    "#556b2f",
    "#c71585",
    "#1e90ff",
    "#ff4500",
    "#6a5acd",
    "#008b8b",
)
PATH_COLOUR, START_COLOUR, GOAL_COLOUR, CORRIDOR_COLOUR = "#0b1f66", "#1a9850", "#7b2d8e", "#e08a00"
# Pixels per metre of plan pictures: a 3 m train is about 120 px long.
PLAN_PX_PER_M = 40
MAX_PICTURE_PX = 3200


def _draw_map(ax: Any, grid_map: Any) -> list[Any]:
    """Draw the map's cell classes; returns legend handles for the classes present."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    from trailerplan.maps.classes import CLASS_NAMES, cell_classes
    from trailerplan.render.mapimage import MAP_COLOURS

    classes = cell_classes(grid_map)
    colours = ["#{:02x}{:02x}{:02x}".format(*rgb) for rgb in MAP_COLOURS]
    xmin, ymin, xmax, ymax = grid_map.extent
    ax.imshow(
        classes,
        cmap=ListedColormap(colours),
        vmin=-0.5,
        vmax=len(colours) - 0.5,
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        interpolation="nearest",
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    present = set(np.unique(classes).tolist())
    return [
        Patch(facecolor=colours[k], edgecolor="#333", label=CLASS_NAMES[k])
        for k in range(1, len(CLASS_NAMES))
        if k in present
    ]


def _arrow(ax: Any, pose: dict[str, Any], colour: str, length: float, label: str) -> Any:
    x, y, yaw = float(pose["x"]), float(pose["y"]), float(pose["yaw"])
    ax.annotate(
        "",
        xy=(x + length * np.cos(yaw), y + length * np.sin(yaw)),
        xytext=(x, y),
        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 2.5, "mutation_scale": 18},
        zorder=6,
    )
    return ax.scatter([x], [y], s=60, color=colour, zorder=7, label=label, edgecolors="white")


def _polys(ax: Any, geom: Any, **style: Any) -> None:
    """Fill each polygon of ``geom`` with its holes left open.

    A footprint that loops round a rack has the rack as a hole: filling only the
    exterior ring would paint over the rack. One path per polygon, its exterior
    counter-clockwise and its holes clockwise, so matplotlib's nonzero fill rule
    leaves the holes empty (and the outline is drawn round them too).
    """
    import shapely
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for g in getattr(geom, "geoms", [geom]):
        if g.is_empty or g.geom_type != "Polygon":
            continue
        g = shapely.geometry.polygon.orient(g, sign=1.0)
        vertices: list[np.ndarray] = []
        codes: list[np.ndarray] = []
        for ring in (g.exterior, *g.interiors):
            xy = np.asarray(shapely.get_coordinates(ring))
            ring_codes = np.full(len(xy), MplPath.LINETO, dtype=MplPath.code_type)
            ring_codes[0], ring_codes[-1] = MplPath.MOVETO, MplPath.CLOSEPOLY
            vertices.append(xy)
            codes.append(ring_codes)
        style = {"fill": True, **style}
        ax.add_patch(PathPatch(MplPath(np.concatenate(vertices), np.concatenate(codes)), **style))


def _view(
    ax: Any, grid_map: Any, geoms: list[Any], points: list[tuple[float, float]], margin: float
) -> tuple:
    """Zoom to the geometry and points (plus a margin), within the map; returns (width, height) m."""
    import shapely

    xs = [p[0] for p in points]
    ys = [p[1] for p in points]
    for g in geoms:
        if not g.is_empty:
            x0, y0, x1, y1 = shapely.bounds(g)
            xs += [x0, x1]
            ys += [y0, y1]
    ex0, ey0, ex1, ey1 = grid_map.extent
    if not xs:
        x0, y0, x1, y1 = ex0, ey0, ex1, ey1
    else:
        x0, x1 = max(ex0, min(xs) - margin), min(ex1, max(xs) + margin)
        y0, y1 = max(ey0, min(ys) - margin), min(ey1, max(ys) + margin)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    return max(x1 - x0, 1.0), max(y1 - y0, 1.0)


def _draw_train(ax: Any, poses: np.ndarray, train: Train, every: int) -> None:
    corners = body_corners(poses[::every], train)
    colours = ["tab:red"] + ["tab:blue"] * (train.n_vehicles - 1)
    for k in range(corners.shape[0]):
        for v in range(corners.shape[1]):
            c = np.vstack([corners[k, v], corners[k, v, :1]])
            ax.plot(c[:, 0], c[:, 1], color=colours[v], lw=0.5, alpha=0.5)
    for v in range(poses.shape[1]):
        ax.plot(poses[:, v, 0], poses[:, v, 1], lw=1.2 if v == 0 else 0.8)


def render_simulation(poses: np.ndarray, train: Train, out: str | Path) -> None:
    """Draw a simulated rollout: every vehicle's track and its bodies at intervals."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 8))
    _draw_train(ax, poses, train, max(1, len(poses) // 25))
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


ZONE_COLOUR = "#d97b00"


def render_speed(plan: Any, out: str | Path | BinaryIO) -> None:
    """The plan's speed profile over its path: speed against distance, where speed zones held it.

    Stretches where a zone's limit held the train (``plan.zone_limit`` finite) are shaded
    and the limit drawn over them, so a slowdown reads as the rule that made it.
    """
    plt = _pyplot()
    if not plan.solved or not len(plan.v):
        raise InvalidRequestError("has no speed profile to draw (status is not solved)", field="plan.status")
    fig, ax = plt.subplots(figsize=(8, 3))
    s, v = np.asarray(plan.s), np.asarray(plan.v)
    ax.plot(s, v, color=PATH_COLOUR, lw=1.5, label="speed")
    if plan.zone_limit is not None:
        limit = np.asarray(plan.zone_limit, dtype=float)
        held = np.isfinite(limit)
        ax.fill_between(
            s, 0, np.nanmax(v) * 1.05, where=held, color=ZONE_COLOUR, alpha=0.2, lw=0, label="in a speed zone"
        )
        ax.plot(s, np.where(held, limit, np.nan), color=ZONE_COLOUR, lw=1.5, ls="--", label="zone limit")
    ax.set_xlabel("distance along the path (m)")
    ax.set_ylabel("speed (m/s)")
    ax.set_xlim(0, float(s[-1]))
    ax.set_ylim(0, None)
    ax.legend(loc="upper right", fontsize="small", frameon=False)
    fig.savefig(out, dpi=100, bbox_inches="tight")
    plt.close(fig)


def render_map(grid_map: Any, out: str | Path, title: str = "") -> None:
    """Draw a map's blocked cells with metre axes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 8))
    _draw_map(ax, grid_map)
    ax.set_title(title)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def render_plan(grid_map: Any, plan: Any, out: str | Path | BinaryIO, title: str | None = None) -> None:
    """Draw a plan, zoomed to it: map classes, each vehicle's footprint, corridor, path, start, goal.

    ``title`` (a mission id, say) heads the picture before the status. A
    ``no_path`` plan still shows its start and goal, and the reason.
    """
    import shapely

    from trailerplan.planner.document import corridor_polygon

    plt = _pyplot()
    inputs = plan.inputs or {}
    ends = [p for p in (inputs.get("start"), inputs.get("goal")) if p]
    points = [(float(p["x"]), float(p["y"])) for p in ends]
    fig, ax = plt.subplots()  # sized below, once the view is known
    dpi = 100
    handles = _draw_map(ax, grid_map)
    w, h = _view(ax, grid_map, [plan.swept], points, margin=4.0)
    scale = min(PLAN_PX_PER_M, MAX_PICTURE_PX / max(w, h))
    fig.set_size_inches(max(5.0, w * scale / dpi) + 3.0, max(4.0, h * scale / dpi) + 1.0)
    names = ["tractor"] + [f"trailer {i}" for i in range(1, plan.train.n_vehicles)]
    if len(plan.poses):
        band = corridor_polygon(plan.poses[:, 0], plan.corridor_left, plan.corridor_right)
        if band is not None:
            _polys(ax, band, facecolor=CORRIDOR_COLOUR, alpha=0.15, edgecolor=CORRIDOR_COLOUR, lw=1, ls="--")
            handles.append(_patch(CORRIDOR_COLOUR, "corridor band", alpha=0.3))
    for v, poly in enumerate(plan.footprints):
        colour = VEHICLE_COLOURS[v % len(VEHICLE_COLOURS)]
        _polys(ax, poly, facecolor=colour, alpha=0.3, edgecolor=colour, lw=0.8)
        handles.append(_patch(colour, f"{names[v]} footprint", alpha=0.5))
    if not shapely.is_empty(plan.swept):
        _polys(ax, plan.swept, fill=False, edgecolor="black", lw=1.0, ls=":")
    if len(plan.poses):
        _draw_bodies(ax, plan.poses, plan.train, max(1, len(plan.poses) // 8))
        (line,) = ax.plot(
            plan.poses[:, 0, 0], plan.poses[:, 0, 1], color=PATH_COLOUR, lw=2, label="tractor path"
        )
        handles.append(line)
    length = max(1.0, 1.5 * (plan.train.bodies[0].front + plan.train.bodies[0].rear))
    if inputs.get("start"):
        handles.append(_arrow(ax, inputs["start"], START_COLOUR, length, "start"))
    if inputs.get("goal"):
        handles.append(_arrow(ax, inputs["goal"], GOAL_COLOUR, length, "goal"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    head = f"{title}: " if title else ""
    if plan.status == "solved":
        ax.set_title(f"{head}solved, {plan.metrics.get('length_m', 0):.1f} m")
    else:
        ax.set_title(f"{head}no path: {plan.reason}"[:140], fontsize="small")
    fig.savefig(out, dpi=dpi, bbox_inches="tight")
    plt.close(fig)


def _patch(colour: str, label: str, alpha: float = 1.0) -> Any:
    from matplotlib.patches import Patch

    return Patch(facecolor=colour, edgecolor=colour, alpha=alpha, label=label)


def _draw_bodies(ax: Any, poses: np.ndarray, train: Train, every: int) -> None:
    corners = body_corners(poses[::every], train)
    for k in range(corners.shape[0]):
        for v in range(corners.shape[1]):
            c = np.vstack([corners[k, v], corners[k, v, :1]])
            colour = VEHICLE_COLOURS[v % len(VEHICLE_COLOURS)]
            ax.fill(c[:, 0], c[:, 1], facecolor=colour, alpha=0.4, edgecolor="#111", lw=0.6, zorder=4)


def render_corridors(
    grid_map: Any,
    plans: list[tuple[str, Any]],
    out: str | Path,
    overlaps: Sequence[tuple[str, str, Any]] = (),
) -> None:
    """Draw every mission's train footprint in its own colour, labelled, with the overlaps in red."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(11, 9))
    handles = _draw_map(ax, grid_map)
    for k, (ident, plan) in enumerate(plans):
        colour = MISSION_COLOURS[k % len(MISSION_COLOURS)]
        _polys(ax, plan.swept, facecolor=colour, alpha=0.35, edgecolor=colour, lw=1.0)
        handles.append(_patch(colour, ident, alpha=0.6))
        if len(plan.poses):
            x, y = plan.poses[len(plan.poses) // 2, 0, :2]
            ax.text(
                x,
                y,
                ident,
                fontsize=7,
                ha="center",
                va="center",
                zorder=8,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": colour, "alpha": 0.85},
            )
    for _a, _b, geom in overlaps:
        _polys(ax, geom, facecolor="#ff0033", alpha=0.85, edgecolor="#7a0014", lw=1.2, zorder=5)
    if overlaps:
        handles.append(_patch("#ff0033", f"overlap ({len(overlaps)} pairs)"))
    _view(ax, grid_map, [p.swept for _, p in plans], [], margin=3.0)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)
    ax.set_title(f"{len(plans)} corridors, {len(overlaps)} conflicting pairs")
    fig.savefig(out, dpi=130, bbox_inches="tight")
    plt.close(fig)
