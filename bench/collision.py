"""Full-train checks per second on nav2-warehouse: FCL alone against FCL behind the pre-checks.

The poses are planner-shaped: a third on open floor, a third near racks and
walls (within half a metre), a third in collision. Both worlds run in the
same process on the same poses, and must agree. Then whole motions from those
poses (0.3-4 m Dubins curves to random targets ahead): the compiled motion pass
(``MotionModel.motion``: one pass, the exact test in FCL's place) against the
step-by-step reference (``MotionModel.motion_reference`` on a world whose undecided
bodies go to FCL, the method before the pass: the baseline), by turns on the same
motions, which must give the same verdicts, and the same poses to 1e-9 m for the
motions that pass. Prints JSON.
"""

from __future__ import annotations

import time

import numpy as np
from common import benchmark_train, emit

from trailerplan.kinematics.rollout import chain_positions
from trailerplan.maps.bundled import load_map
from trailerplan.maps.geometry import GeometryCache
from trailerplan.planner.collision import CollisionWorld
from trailerplan.planner.motion import MotionModel


def planner_shaped_poses(world: CollisionWorld, n: int, rng: np.random.Generator) -> tuple[np.ndarray, dict]:
    m = world.map
    train = world.train
    x0, y0, x1, y1 = m.bounds
    wanted = {"open": n // 3, "near": n // 3, "collision": n - 2 * (n // 3)}
    got: dict[str, list[np.ndarray]] = {k: [] for k in wanted}
    while any(len(got[k]) < wanted[k] for k in wanted):
        tractor = np.column_stack(
            [rng.uniform(x0, x1, 2000), rng.uniform(y0, y1, 2000), rng.uniform(-np.pi, np.pi, 2000)]
        )
        poses = chain_positions(
            tractor, tractor[:, 2:3] + rng.uniform(-0.5, 0.5, (2000, len(train.trailers))), train
        )
        valid = world.valid(poses)
        clear = world.clearance_of(poses)
        for k, mask in (
            ("open", valid & (clear > 1.0)),
            ("near", valid & (clear < 0.5)),
            ("collision", ~valid),
        ):
            room = wanted[k] - len(got[k])
            if room > 0:
                got[k].extend(poses[mask][:room])
    mix = {k: len(v) for k, v in got.items()}
    allp = np.array([p for k in wanted for p in got[k]])
    return allp[rng.permutation(len(allp))], mix


def main(n: int = 6000) -> None:
    m = load_map("nav2-warehouse")
    cache = GeometryCache()
    train = benchmark_train()
    fast = CollisionWorld(m, cache.get(m), train)
    slow = CollisionWorld(m, cache.get(m), train, use_prechecks=False)
    poses, mix = planner_shaped_poses(fast, n, np.random.default_rng(0))
    fast.stats.__init__()  # count only the timed run
    # Planner-sized calls: one motion's worth of poses at a time.
    chunks = np.array_split(poses, max(1, len(poses) // 100))
    t = time.perf_counter()
    a = np.concatenate([slow.valid(c) for c in chunks])
    t_fcl = time.perf_counter() - t
    t = time.perf_counter()
    b = np.concatenate([fast.valid(c) for c in chunks])
    t_pre = time.perf_counter() - t
    motions = motion_figures(fast, poses, np.random.default_rng(1))
    emit(
        {
            "benchmark": "collision",
            "motions": motions,
            "map": m.name,
            "poses": len(poses),
            "mix": mix,
            "bodies_per_pose": train.n_vehicles,
            "fcl_only_checks_per_s": round(len(poses) / t_fcl),
            "prechecked_checks_per_s": round(len(poses) / t_pre),
            "ratio_prechecked_to_fcl_only": round(t_fcl / t_pre, 2),
            "bodies_decided_by_prechecks": round(
                (fast.stats.pre_free + fast.stats.pre_hit) / max(1, fast.stats.bodies), 3
            ),
            "verdicts_agree": bool((a == b).all()),
        }
    )


def motion_figures(world: CollisionWorld, poses: np.ndarray, rng: np.random.Generator) -> dict:
    """Motions per second of the compiled pass and of the reference, on the same motions."""
    fused = MotionModel(world, 0.05)
    # The baseline is the step-by-step path on a world of its own, whose bodies the
    # pre-check leaves undecided go to FCL: the motion check as it was before the pass.
    baseline = CollisionWorld(world.map, world._geometry, world.train)
    baseline.exact = False
    reference = MotionModel(baseline, 0.05)
    reference.fused = False
    states = np.array([fused.state_of(p) for p in poses])
    d = rng.uniform(0.3, 4.0, len(states))
    heading = states[:, 2] + rng.uniform(-1.5, 1.5, len(states))
    targets = np.column_stack(
        [
            states[:, 0] + d * np.cos(heading),
            states[:, 1] + d * np.sin(heading),
            heading + rng.uniform(-1, 1, len(d)),
        ]
    )
    fused.motion(states[0], targets[0])  # loads (or compiles) the pass
    spent = {"fused": 0.0, "reference": 0.0}
    same_verdicts = same_poses = valid = 0
    exact_before = world.stats.exact
    for chunk in np.array_split(np.arange(len(states)), 10):  # by turns, so noise falls on both
        got = {}
        for name, model in (("fused", fused), ("reference", reference)):
            t = time.perf_counter()
            got[name] = [model.motion(states[i], targets[i]) for i in chunk]
            spent[name] += time.perf_counter() - t
        for a, b in zip(got["fused"], got["reference"], strict=True):
            same_verdicts += a[0] == b[0]
            valid += bool(a[0])
            # A passed motion's poses (the ones the planner uses), to rounding: the pass
            # carries headings as vectors.
            same_poses += bool(
                not a[0] or (a[1].shape == b[1].shape and np.allclose(a[1], b[1], rtol=0, atol=1e-9))
            )
    return {
        "motions": len(states),
        "fused_motions_per_s": round(len(states) / spent["fused"]),
        "reference_motions_per_s": round(len(states) / spent["reference"]),
        "ratio_fused_to_reference": round(spent["reference"] / spent["fused"], 2),
        "verdicts_agree": same_verdicts == len(states),
        "valid_motions": valid,
        "poses_agree_within_1e-9_m": same_poses == len(states),
        "exact_tests": world.stats.exact - exact_before,
        "fcl_calls_baseline": baseline.stats.fcl,
    }


if __name__ == "__main__":
    main()
