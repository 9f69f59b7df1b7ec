"""Simulate a train along a line/arc reference (``trailerplan simulate``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trailerplan.errors import InvalidRequestError
from trailerplan.kinematics.analysis import Corridor, corridor, extended_path, tracking_errors
from trailerplan.kinematics.path import DEFAULT_SAMPLE_SPACING, parse_segments, sample_segments
from trailerplan.kinematics.rollout import rollout
from trailerplan.kinematics.train import Train
from trailerplan.planner.document import read_json_file

__all__ = ["Simulation", "load_reference", "simulate"]


def load_reference(path: str | Path) -> dict[str, Any]:
    """Read a reference file ``{"segments": [...], "start"?: [x, y, yaw]}``."""
    path = Path(path)
    doc = read_json_file(path)
    if not isinstance(doc, dict):
        raise InvalidRequestError("must be a JSON object", source=str(path))
    unknown = set(doc) - {"segments", "start"}
    if unknown:
        raise InvalidRequestError(f"unknown key(s) {', '.join(sorted(unknown))}", source=str(path))
    if "segments" not in doc:
        raise InvalidRequestError("is required", field="segments", source=str(path))
    doc["segments"] = parse_segments(doc["segments"], source=str(path))
    start = doc.get("start", [0.0, 0.0, 0.0])
    if (
        not isinstance(start, list)
        or len(start) != 3
        or not all(isinstance(v, int | float) and np.isfinite(v) for v in start)
    ):
        raise InvalidRequestError("must be [x, y, yaw]", field="start", source=str(path))
    doc["start"] = [float(v) for v in start]
    return doc


@dataclass(frozen=True, slots=True)
class Simulation:
    """A simulated drive: poses (K, N+1, 3), arc length (K,), errors (K, N), corridor."""

    poses: np.ndarray
    s: np.ndarray
    errors: np.ndarray
    corridor: Corridor

    def to_dict(self) -> dict[str, Any]:
        """The JSON document ``trailerplan simulate`` writes."""
        return {
            "max_tracking_error_m": [round(float(v), 6) for v in self.errors.max(axis=0)],
            "final_tracking_error_m": [round(float(v), 6) for v in self.errors[-1]],
            "corridor": {
                "left_m": round(self.corridor.left, 6),
                "right_m": round(self.corridor.right, 6),
                "width_m": round(self.corridor.width, 6),
            },
            "s": np.round(self.s, 6).tolist(),
            "poses": np.round(self.poses, 6).tolist(),
        }


def simulate(train: Train, reference: dict[str, Any], spacing: float = DEFAULT_SAMPLE_SPACING) -> Simulation:
    """Drive the reference from a straight train and measure tracking and corridor.

    The tractor's path counts as extended straight backwards from the start
    (where the trailers lie), so errors are zero at the start.
    """
    poses, s = sample_segments(reference["segments"], reference["start"], spacing)
    train_poses = rollout(poses, train)
    path_xy = extended_path(poses, train)
    errors = tracking_errors(train_poses, path_xy)
    return Simulation(train_poses, s, errors, corridor(train_poses, train, path_xy))
