"""Body rectangles and hitch points of a posed train.

All inputs are poses ``(..., N+1, 3)`` (``[x, y, yaw]`` of vehicles 0..N, metres
and radians); outputs are map-frame coordinates in metres.
"""

from __future__ import annotations

import numpy as np

from trailerplan.kinematics.train import Train

__all__ = ["body_centres", "body_corners", "hitch_points"]


def _centre_offsets(train: Train) -> np.ndarray:
    return np.array([b.centre_offset for b in train.bodies])


def body_centres(poses: np.ndarray, train: Train) -> np.ndarray:
    """(..., N+1, 2) centre of every body rectangle."""
    poses = np.asarray(poses, dtype=float)
    off = _centre_offsets(train)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    return np.stack([poses[..., 0] + off * c, poses[..., 1] + off * s], axis=-1)


def body_corners(poses: np.ndarray, train: Train) -> np.ndarray:
    """(..., N+1, 4, 2) corners of every body, counter-clockwise from front-left... front-right.

    Order: rear-right, front-right, front-left, rear-left (counter-clockwise).
    """
    poses = np.asarray(poses, dtype=float)
    front = np.array([b.front for b in train.bodies])
    rear = np.array([b.rear for b in train.bodies])
    half_w = np.array([b.width / 2 for b in train.bodies])
    local_x = np.stack([-rear, front, front, -rear], axis=-1)  # (N+1, 4)
    local_y = np.stack([-half_w, -half_w, half_w, half_w], axis=-1)
    c = np.cos(poses[..., 2])[..., None]
    s = np.sin(poses[..., 2])[..., None]
    x = poses[..., 0:1] + c * local_x - s * local_y
    y = poses[..., 1:2] + s * local_x + c * local_y
    return np.stack([x, y], axis=-1)


def hitch_points(poses: np.ndarray, train: Train) -> np.ndarray:
    """(..., N, 2) hitch point of every trailer: ``D_i`` behind vehicle i-1's axle."""
    poses = np.asarray(poses, dtype=float)
    front = poses[..., :-1, :]
    d = train.hitch_offsets
    return np.stack(
        [front[..., 0] - d * np.cos(front[..., 2]), front[..., 1] - d * np.sin(front[..., 2])],
        axis=-1,
    )
