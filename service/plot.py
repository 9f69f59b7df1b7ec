"""Optional pictures of maps, simulations and plans (needs matplotlib).

matplotlib is imported inside the functions so that nothing else pays for it
and the rest of the package works without it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.geometry import body_corners
from trailerplan.kinematics.train import Train

__all__ = ["render_map", "render_plan", "render_simulation"]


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


def _draw_map(ax: Any, grid_map: Any) -> None:
    xmin, ymin, xmax, ymax = grid_map.extent
    ax.imshow(
        np.where(grid_map.blocked, 0.15, 1.0),
        cmap="gray",
        vmin=0,
        vmax=1,
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        interpolation="nearest",
    )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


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


def render_map(grid_map: Any, out: str | Path, title: str = "") -> None:
    """Draw a map's blocked cells with metre axes."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8, 8))
    _draw_map(ax, grid_map)
    ax.set_title(title)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def render_plan(grid_map: Any, plan: Any, out: str | Path | BinaryIO) -> None:
    """Draw the map, the tractor path, each vehicle's swept footprint and the train at intervals."""
    import shapely

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 9))
    _draw_map(ax, grid_map)
    cmap = plt.get_cmap("tab10")
    for v, poly in enumerate(plan.footprints):
        for g in getattr(poly, "geoms", [poly]):
            xy = np.asarray(shapely.get_coordinates(g.exterior))
            ax.fill(xy[:, 0], xy[:, 1], color=cmap(v % 10), alpha=0.25, lw=0)
    if len(plan.poses):
        _draw_train(ax, plan.poses, plan.train, max(1, len(plan.poses) // 15))
    ax.set_title(f"{plan.status}: {plan.metrics.get('length_m', 0):.1f} m")
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)


def render_corridors(grid_map: Any, plans: list[tuple[str, Any]], out: str | Path) -> None:
    """Draw every mission's train footprint on the map, one colour each."""
    import shapely

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 9))
    _draw_map(ax, grid_map)
    cmap = plt.get_cmap("tab20")
    for k, (ident, plan) in enumerate(plans):
        for j, g in enumerate(getattr(plan.swept, "geoms", [plan.swept])):
            xy = np.asarray(shapely.get_coordinates(g.exterior))
            ax.fill(xy[:, 0], xy[:, 1], color=cmap(k % 20), alpha=0.35, lw=0, label=ident if j == 0 else None)
    if plans:
        ax.legend(loc="upper right", fontsize="small")
    ax.set_title(f"{len(plans)} corridors")
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
