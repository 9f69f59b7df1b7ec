"""``trailerplan audit --vary``: which hitch geometry makes the train fit? One audit per design variant.

A sweep varies one key of the train (``hitch_offset``, ``link_length``,
``max_hitch_angle`` for every trailer or one trailer index, or the count of
``trailers``, the last one copied) over ``START:STOP:STEP``, re-runs the audit
for each variant, and reports per variant: the share of moves drivable, the
worst clearance of a drivable move, the widest corridor, and at the network's
tightest turn (chosen on the first variant, then kept) the last trailer's
off-tracking both ways:

- ``steady_offtracking_m``: in steady state on a circle of that turn's radius,
  *measured* by driving the train round the circle until it settles;
  ``formula_offtracking_m`` is the paper's closed form (``R_i^2 = R_{i-1}^2 +
  D^2 - L^2``, what ``trailerplan analyze`` gives), which it must match;
- ``max_offtracking_m``: as driven through the turn itself, the largest
  (signed: positive inside the turn). A turn is far too short for the train to
  settle, so the two differ.

Where the paper predicts an optimum (off-tracking vanishes at D = L for
off-axle hitches on a steady turn), the sweep says so, and its plot marks it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trailerplan.errors import InvalidInputError, InvalidRequestError, InvalidTrainError
from trailerplan.fleet.audit import Audit, AuditOptions, Move, MoveRunner, run_audit
from trailerplan.fleet.batch import atomic_write
from trailerplan.kinematics.analysis import extended_path, lateral_offsets, steady_state
from trailerplan.kinematics.path import Arc, fillet_polyline, sample_segments
from trailerplan.kinematics.rollout import rollout
from trailerplan.kinematics.train import MAX_TRAILERS, Train, train_from_mapping, train_to_mapping
from trailerplan.maps.model import MapLimits
from trailerplan.maps.refs import MapRef
from trailerplan.maps.routegraph import RouteGraph

__all__ = [
    "MAX_VARIANTS",
    "SWEEP_KEYS",
    "Sweep",
    "Vary",
    "driven_offtracking",
    "measured_steady_offtracking",
    "parse_vary",
    "run_sweep",
    "vary_train",
    "write_sweep",
]

SWEEP_KEYS = ("hitch_offset", "link_length", "trailers", "max_hitch_angle")
# Variants one sweep may run (each is a whole audit).
MAX_VARIANTS = 25
# Trailer counts a sweep may ask for.
MAX_SWEEP_TRAILERS = 16
_VARY = re.compile(r"^(?P<key>[a-z_]+)(\[(?P<index>\d{1,3})\])?=(?P<range>.+)$")


@dataclass(frozen=True, slots=True)
class Vary:
    """What a sweep varies: ``key`` from ``start`` to ``stop`` (inclusive) by ``step``.

    Attributes:
        index: The one trailer to vary (0-based, as in ``trailers[0]``), or ``None`` for every trailer.

    >>> Vary("hitch_offset", 0.1, 0.9, 0.1).values()
    (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)
    """

    key: str
    start: float
    stop: float
    step: float
    index: int | None = None

    def __post_init__(self) -> None:
        if self.key not in SWEEP_KEYS:
            from trailerplan.errors import suggest

            raise InvalidRequestError(
                f"unknown key {self.key!r}{suggest(self.key, SWEEP_KEYS)}", field="vary"
            )
        for name in ("start", "stop", "step"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise InvalidRequestError(f"{name} must be a finite number, got {v!r}", field="vary")
        if self.step <= 0 or self.stop < self.start:
            raise InvalidRequestError(
                f"needs START <= STOP and STEP > 0, got {self.start:g}:{self.stop:g}:{self.step:g}",
                field="vary",
            )
        count = math.floor((self.stop - self.start) / self.step + 1e-9) + 1
        if count > MAX_VARIANTS:
            raise InvalidRequestError(
                f"makes {count} variants, over the limit of {MAX_VARIANTS}: take a larger step", field="vary"
            )
        if self.key == "trailers":
            if self.index is not None:
                raise InvalidRequestError("trailers counts the trailers: it takes no index", field="vary")
            if any(v != int(v) for v in (self.start, self.stop, self.step)):
                raise InvalidRequestError("trailers takes whole numbers", field="vary")
            if not 0 <= self.start <= self.stop <= MAX_SWEEP_TRAILERS:
                raise InvalidRequestError(f"trailers must lie in 0..{MAX_SWEEP_TRAILERS}", field="vary")

    def values(self) -> tuple[float, ...]:
        """The variants' values, rounded to the step's precision."""
        count = math.floor((self.stop - self.start) / self.step + 1e-9) + 1
        digits = max(0, 9 - math.floor(math.log10(self.step)))
        return tuple(round(self.start + k * self.step, min(digits, 12)) for k in range(count))

    @property
    def label(self) -> str:
        """``hitch_offset (every trailer)``, ``link_length of trailers[1]``, ``trailers``."""
        if self.key == "trailers":
            return "trailers (count)"
        return (
            f"{self.key} of trailers[{self.index}]"
            if self.index is not None
            else f"{self.key} (every trailer)"
        )


def parse_vary(text: str) -> Vary:
    """Read ``KEY=START:STOP:STEP`` or ``KEY[I]=START:STOP:STEP`` (the CLI's ``--vary``).

    >>> parse_vary("link_length[1]=0.4:0.8:0.2")
    Vary(key='link_length', start=0.4, stop=0.8, step=0.2, index=1)

    Raises:
        InvalidRequestError: a malformed range or key, or too many variants.
    """
    m = _VARY.match(text.strip()) if len(text) <= 200 else None
    if m is None:
        raise InvalidRequestError(
            f"expected KEY=START:STOP:STEP or KEY[I]=START:STOP:STEP, got {text[:60]!r}", field="--vary"
        )
    parts = m["range"].split(":")
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise InvalidRequestError(
            f"expected START:STOP:STEP numbers, got {m['range'][:60]!r}", field="--vary"
        ) from None
    try:
        return Vary(m["key"], start, stop, step, None if m["index"] is None else int(m["index"]))
    except InvalidRequestError as exc:
        raise InvalidRequestError(exc.problem, field="--vary") from None


def vary_train(train: Train, vary: Vary, value: float) -> Train:
    """The train with the key set to ``value`` (validated as any train spec is).

    Raises:
        InvalidTrainError: the variant is no valid train (naming the field), or the index is out of range.
    """
    spec = train_to_mapping(train)
    trailers = spec["trailers"]
    if vary.key == "trailers":
        n = int(value)
        if n > len(trailers):
            if not trailers:
                raise InvalidTrainError("has no trailer to copy for more", field="trailers")
            trailers = trailers + [dict(trailers[-1]) for _ in range(n - len(trailers))]
        spec["trailers"] = trailers[:n]
    else:
        if vary.index is not None and vary.index >= len(trailers):
            raise InvalidTrainError(
                f"the train has {len(trailers)} trailers: no trailers[{vary.index}] to vary", field="trailers"
            )
        for i in [vary.index] if vary.index is not None else range(len(trailers)):
            trailers[i][vary.key] = float(value)
    spec["name"] = f"{train.name or 'train'} {vary.key}={value:g}"[:200]
    return train_from_mapping(spec, max_trailers=MAX_TRAILERS)


def measured_steady_offtracking(train: Train, radius: float) -> float:
    """The last trailer's off-tracking (m, positive inside) once settled on a circle of ``radius``.

    The tractor's axle runs on the circle for at least four laps and 20 train
    lengths; the last trailer's distance from the centre is then its steady radius.
    """
    laps = max(4.0, 20 * train.length / (2 * math.pi * radius))
    poses, _ = sample_segments([Arc(radius, 2 * math.pi * laps)], spacing=0.01)
    last = rollout(poses, train)[-1, -1, :2]
    return float(radius - math.hypot(last[0], last[1] - radius))


def driven_offtracking(move: Move, train: Train, radius: float) -> float:
    """The last trailer's largest off-tracking through a move as drawn (m; positive inside the turn)."""
    path = fillet_polyline(move.points, radius)
    poses = rollout(path.poses, train)
    corner = next(c for c in path.corners if c.vertex == move.vertex)
    k0 = path.index_at(corner.s_start)
    side = lateral_offsets(poses[k0:, -1, :2], extended_path(path.poses, train))
    inside = side * math.copysign(1.0, move.turn_rad)
    return float(inside[int(np.argmax(np.abs(inside)))])


@dataclass(frozen=True, slots=True)
class Sweep:
    """A finished sweep: what was varied, and one row of figures per variant."""

    vary: Vary
    map_name: str
    train: Train
    rows: tuple[dict[str, Any], ...]
    tightest_turn: dict[str, Any] | None
    prediction: dict[str, Any] | None
    elapsed_s: float

    def to_dict(self) -> dict[str, Any]:
        """The sweep's JSON document (``sweep.json``)."""
        return {
            "key": self.vary.key,
            "index": self.vary.index,
            "label": self.vary.label,
            "range": [self.vary.start, self.vary.stop, self.vary.step],
            "map": self.map_name,
            "train": self.train.name or "unnamed",
            "tightest_turn": self.tightest_turn,
            "prediction": self.prediction,
            "rows": list(self.rows),
            "elapsed_s": round(self.elapsed_s, 2),
        }


def _prediction(train: Train, vary: Vary, radius: float | None) -> dict[str, Any] | None:
    """The paper's steady-state off-tracking along the swept key, and its optimum where it predicts one."""
    if radius is None or vary.key not in ("hitch_offset", "link_length"):
        return None
    values = np.linspace(vary.start, vary.stop, 60)
    formula: list[float | None] = []
    for v in values:
        try:
            formula.append(round(steady_state(vary_train(train, vary, float(v)), radius)[-1].offtracking, 6))
        except InvalidInputError:
            formula.append(None)
    off_axle = all(t.hitch == "off_axle" for t in train.trailers)
    optimum = label = None
    if (
        off_axle
        and vary.index is None
        and len({(t.hitch_offset, t.link_length) for t in train.trailers}) <= 1
    ):
        other = (
            train.trailers[0].link_length if vary.key == "hitch_offset" else train.trailers[0].hitch_offset
        )
        if vary.start <= other <= vary.stop:
            optimum = other
            label = f"paper: least at D = L = {other:g} m"
    return {
        "values": [round(float(v), 6) for v in values],
        "formula_offtracking_m": formula,
        "optimum": optimum,
        "optimum_label": label,
        "radius_m": radius,
    }


def run_sweep(
    map_ref: MapRef,
    train: Train,
    graph: RouteGraph,
    vary: Vary,
    options: AuditOptions = AuditOptions(fallback_time_s=0.0),  # noqa: B008 - frozen value
    runner: Callable[[], MoveRunner] | None = None,
    *,
    workers: int | None = None,
    cluster: str | None = None,
    progress: Callable[[str], None] = lambda line: None,
    limits: MapLimits = MapLimits(),  # noqa: B008 - frozen value
) -> Sweep:
    """Audit every variant of the train; the figures of each, and the paper's prediction.

    Args:
        map_ref: The map, by reference.
        train: The train whose key is varied.
        graph: The validated route graph.
        vary: What to vary, over which range.
        options: The audits' options (default: no planner for failing moves).
        runner: Makes a fresh runner per variant (default as :func:`run_audit`'s).
        workers: Local processes for the default runner.
        cluster: Dask scheduler address for the default runner.
        progress: Called with a line after every variant.
        limits: Map limits for loading the map here.

    Raises:
        InvalidInputError: a variant that is no valid train (checked for all before any audit runs).
    """
    t0 = time.monotonic()
    values = vary.values()
    trains = [vary_train(train, vary, v) for v in values]
    rows: list[dict[str, Any]] = []
    turn_id: str | None = None
    turn_info: dict[str, Any] | None = None
    for k, (value, variant) in enumerate(zip(values, trains, strict=True)):
        audit = run_audit(
            map_ref,
            variant,
            graph,
            options,
            runner() if runner else None,
            workers=workers,
            cluster=cluster,
            limits=limits,
        )
        if turn_id is None:
            pick = audit.tightest_turn()
            if pick is not None:
                turn_id = audit.moves[pick].id
                move = audit.moves[pick]
                turn_info = {
                    "id": turn_id,
                    "node": move.node,
                    "turn_deg": round(math.degrees(move.turn_rad), 2),
                    "radius_m": audit.results[pick].radius_m,
                }
        rows.append(_row(value, variant, audit, turn_id))
        progress(
            f"[{k + 1}/{len(values)}] {vary.key}={value:g}: "
            f"{100 * (rows[-1]['share_drivable'] or 0):.1f} % drivable"
        )
    radius = turn_info["radius_m"] if turn_info else None
    return Sweep(
        vary,
        audit.map_name,
        train,
        tuple(rows),
        turn_info,
        _prediction(train, vary, radius),
        time.monotonic() - t0,
    )


def _row(value: float, train: Train, audit: Audit, turn_id: str | None) -> dict[str, Any]:
    s = audit.summary()
    row: dict[str, Any] = {
        "value": value,
        "moves": s["moves"],
        "share_drivable": s["share_drivable"],
        "share_drivable_edges": s["share_drivable_edges"],
        "share_drivable_turns": s["share_drivable_turns"],
        "worst_clearance_m": s["worst_clearance_m"],
        "widest_corridor_m": s["widest_corridor_m"],
        "steady_offtracking_m": None,
        "formula_offtracking_m": None,
        "max_offtracking_m": None,
        "turn_verdict": None,
        "note": "",
    }
    k = next((i for i, m in enumerate(audit.moves) if m.id == turn_id), None)
    if k is None or not train.trailers:
        return row
    move, result = audit.moves[k], audit.results[k]
    radius = audit.radius
    row["turn_verdict"] = result.verdict
    row["max_offtracking_m"] = round(driven_offtracking(move, train, radius), 4)
    try:
        row["formula_offtracking_m"] = round(steady_state(train, radius)[-1].offtracking, 4)
        row["steady_offtracking_m"] = round(measured_steady_offtracking(train, radius), 4)
    except InvalidInputError as exc:
        row["note"] = exc.problem
    return row


_SWEEP_FIELDS = (
    "value",
    "share_drivable",
    "share_drivable_edges",
    "share_drivable_turns",
    "worst_clearance_m",
    "widest_corridor_m",
    "steady_offtracking_m",
    "formula_offtracking_m",
    "max_offtracking_m",
    "turn_verdict",
    "note",
)


def sweep_table(doc: dict[str, Any]) -> str:
    """The sweep as a Markdown table, one row per variant."""
    head = [doc["key"], "drivable", "edges", "turns", "worst clearance (m)", "widest corridor (m)"]
    head += ["steady off-tracking (m)", "paper's formula (m)", "as driven (m)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def f(v: Any, pct: bool = False) -> str:
        if v is None:
            return "–"
        return f"{100 * v:.1f} %" if pct else f"{v:g}"

    for r in doc["rows"]:
        cells = [f(r["value"]), f(r["share_drivable"], True), f(r["share_drivable_edges"], True)]
        cells += [f(r["share_drivable_turns"], True), f(r["worst_clearance_m"]), f(r["widest_corridor_m"])]
        cells += [f(r["steady_offtracking_m"]), f(r["formula_offtracking_m"]), f(r["max_offtracking_m"])]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_sweep(sweep: Sweep, out: Path, stamp: str = "") -> dict[str, Any]:
    """Write ``sweep.json``, ``sweep.csv``, ``sweep.md`` (the table), ``sweep.png`` (the plot) to ``out``."""
    from trailerplan.render.audit_plot import render_sweep

    out.mkdir(parents=True, exist_ok=True)
    doc = sweep.to_dict()
    atomic_write(out / "sweep.json", json.dumps(doc, indent=1, allow_nan=False))
    buf = io.StringIO()
    w = csv.DictWriter(buf, _SWEEP_FIELDS, extrasaction="ignore")
    w.writeheader()
    w.writerows(doc["rows"])
    atomic_write(out / "sweep.csv", buf.getvalue())
    atomic_write(out / "sweep.md", sweep_table(doc))
    render_sweep(doc, out / "sweep.png", stamp)
    return doc
