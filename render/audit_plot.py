"""Pictures of a route audit and of a design sweep (needs matplotlib, imported inside the functions)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from trailerplan.render.audit_report import CLEARANCE_BINS, VERDICT_COLOURS, clearance_colour
from trailerplan.render.plot import _draw_map, _pyplot

__all__ = ["render_audit", "render_sweep"]


def render_audit(grid_map: Any, doc: Mapping[str, Any], out: str | Path, stamp: str = "") -> None:
    """The map with every move coloured by its clearance, failures red (blocked) and purple (limits).

    Args:
        grid_map: The audited map.
        doc: The audit document (``Audit.to_dict()``).
        out: The PNG to write.
        stamp: A line of small print (what drew it, when).
    """
    plt = _pyplot()
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D

    xmin, ymin, xmax, ymax = grid_map.extent
    aspect = (ymax - ymin) / max(1e-9, xmax - xmin)
    fig, ax = plt.subplots(figsize=(9.0, min(14.0, 1.2 + 7.0 * aspect)))
    _draw_map(ax, grid_map)
    moves = doc["moves"]
    # Drivable moves first, failures on top; edges thicker than the turns drawn over them.
    order = sorted(moves, key=lambda m: (m["verdict"] != "drivable", m["kind"] == "turn"))
    segs, colours, widths = [], [], []
    for m in order:
        if len(m["path"]) < 2:
            continue
        segs.append(np.asarray(m["path"], dtype=float))
        colours.append(clearance_colour(m["verdict"], m["min_clearance_m"]))
        bad = m["verdict"] != "drivable"
        widths.append(3.2 if bad else (2.6 if m["kind"] == "edge" else 1.4))
    ax.add_collection(LineCollection(segs, colors=colours, linewidths=widths, capstyle="round", zorder=3))
    hits = np.array([m["contact"]["point"] for m in moves if m["contact"]], dtype=float).reshape(-1, 2)
    if len(hits):
        ax.scatter(hits[:, 0], hits[:, 1], marker="x", s=28, color="black", lw=1.2, zorder=5)
    handles = [Line2D([], [], color=c, lw=3, label=label) for _, c, label in CLEARANCE_BINS]
    handles += [
        Line2D([], [], color=VERDICT_COLOURS["blocked"], lw=3, label="blocked"),
        Line2D([], [], color=VERDICT_COLOURS["limit"], lw=3, label="beyond the limits"),
        Line2D([], [], color="black", marker="x", lw=0, label="first contact"),
    ]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    s = doc["summary"]
    ax.set_title(
        f"{doc['map']['name']}: {s['drivable']} of {s['moves']} moves drivable "
        f"({100 * s['share_drivable']:.1f} %), train {doc['train'].get('name') or 'unnamed'}",
        fontsize=10,
    )
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    if stamp:
        fig.text(0.99, 0.005, stamp, ha="right", fontsize=7, color="grey")
    fig.tight_layout()
    # The legend stands outside the axes: the saved picture grows to hold it.
    fig.savefig(out, dpi=110, bbox_inches="tight", metadata={"Description": stamp} if stamp else None)
    plt.close(fig)


def render_sweep(doc: Mapping[str, Any], out: str | Path, stamp: str = "") -> None:
    """Each figure of a sweep against the varied key; the paper's prediction beside the measured off-tracking.

    Args:
        doc: The sweep document (``Sweep.to_dict()``): ``key``, ``rows`` and ``prediction``.
        out: The PNG to write.
        stamp: A line of small print.
    """
    plt = _pyplot()
    rows: Sequence[Mapping[str, Any]] = doc["rows"]
    key = doc["label"]
    x = np.array([r["value"] for r in rows], dtype=float)

    def col(name: str) -> np.ndarray:
        return np.array([np.nan if r[name] is None else r[name] for r in rows], dtype=float)

    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5))
    ax = axes[0, 0]
    ax.plot(x, 100 * col("share_drivable"), "o-", color="tab:green", label="all moves")
    ax.plot(x, 100 * col("share_drivable_turns"), "s--", color="tab:olive", ms=4, label="turns")
    ax.set_ylabel("drivable (%)")
    ax.set_title("share of moves drivable", fontsize=10)
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(x, col("worst_clearance_m"), "o-", color="tab:orange")
    ax.set_ylabel("m")
    ax.set_title("worst clearance of a drivable move", fontsize=10)
    ax = axes[1, 0]
    ax.plot(x, col("widest_corridor_m"), "o-", color="tab:blue")
    ax.set_ylabel("m")
    ax.set_title("widest swept corridor", fontsize=10)
    ax = axes[1, 1]
    turn = doc.get("tightest_turn") or {}
    ax.plot(
        x,
        col("steady_offtracking_m"),
        "o",
        color="tab:red",
        label="steady state, measured (simulated circle)",
    )
    pred = doc.get("prediction")
    if pred:
        fx = np.asarray(pred["values"], dtype=float)
        ax.plot(
            fx, pred["formula_offtracking_m"], "-", color="tab:red", lw=1, alpha=0.7, label="paper's formula"
        )
        if pred.get("optimum") is not None:
            ax.axvline(pred["optimum"], color="k", ls=":", lw=1.2)
            ax.annotate(
                pred["optimum_label"],
                (pred["optimum"], 0),
                xytext=(6, 28),
                textcoords="offset points",
                fontsize=8,
                arrowprops={"arrowstyle": "->", "lw": 0.8},
            )
    ax.plot(
        x, col("max_offtracking_m"), "s--", color="tab:purple", label="as driven through the turn (largest)"
    )
    ax.axhline(0, color="grey", lw=0.6)
    radius = turn.get("radius_m")
    ax.set_title(
        f"last trailer's off-tracking, tightest turn {turn.get('id', '–')}"
        + (f" (R = {radius:.2f} m)" if radius else ""),
        fontsize=9,
    )
    ax.set_ylabel("m (positive: inside the tractor's path)")
    ax.legend(fontsize=7)
    for a in axes.ravel():
        a.set_xlabel(key)
        a.grid(alpha=0.3)
    fig.suptitle(f"design sweep of {key} on {doc['map']} ({doc['train']})", fontsize=11)
    if stamp:
        fig.text(0.99, 0.005, stamp, ha="right", fontsize=7, color="grey")
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Description": stamp} if stamp else None)
    plt.close(fig)
