"""Rollout throughput: a batch of 1000 candidate arcs from 1000 states in one vectorised call.

Baseline in the same process: the same 1000 rollouts one at a time. Prints JSON.
"""

from __future__ import annotations

import time

import numpy as np
from common import benchmark_train, emit

from trailerplan.kinematics.path import Arc, sample_segments
from trailerplan.kinematics.rollout import rollout


def main(batch: int = 1000, length: float = 2.0, spacing: float = 0.05) -> None:
    train = benchmark_train()
    rng = np.random.default_rng(0)
    radius = rng.uniform(1.2, 6.0, batch)
    angle = np.sign(rng.uniform(-1, 1, batch)) * length / radius
    k = int(np.ceil(length / spacing)) + 1
    tractor = np.stack(
        [
            sample_segments(
                [Arc(r, a)],
                (rng.uniform(-10, 10), rng.uniform(-10, 10), rng.uniform(-3, 3)),
                spacing=length / (k - 1),
            )[0]
            for r, a in zip(radius, angle, strict=True)
        ]
    )
    yaws = tractor[:, :1, 2] + rng.uniform(-0.4, 0.4, (batch, len(train.trailers)))
    # Warm up: the first call loads (or compiles) the numba kernel.
    rollout(tractor[:2], train, yaws[:2])
    rollout(tractor[0], train, yaws[0])
    t = time.perf_counter()
    batched = rollout(tractor, train, yaws)
    t_batch = time.perf_counter() - t
    t = time.perf_counter()
    single = [rollout(tractor[b], train, yaws[b]) for b in range(batch)]
    t_single = time.perf_counter() - t
    err = float(np.abs(batched - np.stack(single)).max())
    steps = batch * (k - 1) * len(train.trailers)
    emit(
        {
            "benchmark": "rollout",
            "train": train.name,
            "batch": batch,
            "samples_per_rollout": k,
            "batch_s": round(t_batch, 4),
            "one_at_a_time_s": round(t_single, 4),
            "batch_rollouts_per_s": round(batch / t_batch),
            "single_rollouts_per_s": round(batch / t_single),
            "speedup_batch_vs_single": round(t_single / t_batch, 2),
            "trailer_steps_per_s_batch": round(steps / t_batch),
            "max_difference_batch_vs_single": err,
        }
    )


if __name__ == "__main__":
    main()
