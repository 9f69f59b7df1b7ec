"""Draw the figures of docs/trains.md: one per hitch type, and each train on a 3 m circle.

    python docs/figures.py        # writes docs/figures/*.png, stamped with commit and date

Each picture is made from the package itself (train specs from ``examples/``,
steady states from :func:`trailerplan.kinematics.analysis.steady_state`), so a
change of the model shows in the figures when they are drawn again.
"""

from __future__ import annotations

import datetime
import math
import subprocess
import sys
from pathlib import Path

import numpy as np

from trailerplan import load_train
from trailerplan.kinematics.analysis import steady_state
from trailerplan.kinematics.geometry import body_corners, hitch_points
from trailerplan.kinematics.rollout import chain_positions
from trailerplan.kinematics.train import train_to_mapping

HERE = Path(__file__).resolve().parent
EXAMPLES = HERE.parent / "examples"
COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e"]


def _stamp() -> str:
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True, cwd=HERE
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return f"drawn by docs/figures.py at commit {commit} on {datetime.date.today().isoformat()}"


def _draw_train(ax, train, poses, label_links: bool) -> None:
    corners = body_corners(poses[None], train)[0]
    hitches = hitch_points(poses[None], train)[0] if train.trailers else np.zeros((0, 2))
    for v, quad in enumerate(corners):
        c = COLOURS[v % len(COLOURS)]
        ax.fill(*np.vstack([quad, quad[:1]]).T, color=c, alpha=0.25, lw=1.5, ec=c)
        ax.plot(*poses[v, :2], "o", color=c, ms=5)
        ax.annotate(
            "tractor" if v == 0 else f"trailer {v}",
            poses[v, :2],
            xytext=(4, -12),
            textcoords="offset points",
            fontsize=8,
            color=c,
        )
    for i, t in enumerate(train.trailers, start=1):
        front, hitch, axle = poses[i - 1, :2], hitches[i - 1], poses[i, :2]
        ax.plot(*np.array([front, hitch]).T, "-", color="k", lw=1)
        ax.plot(*np.array([hitch, axle]).T, "-", color="k", lw=2)
        ax.plot(*hitch, "kx", ms=7)
        if label_links:
            if t.hitch_offset > 0:
                ax.annotate(
                    f"D = {t.hitch_offset:g} m",
                    (front + hitch) / 2,
                    xytext=(0, 8),
                    textcoords="offset points",
                    fontsize=8,
                    ha="center",
                )
            ax.annotate(
                f"L = {t.link_length:g} m",
                (hitch + axle) / 2,
                xytext=(0, -14),
                textcoords="offset points",
                fontsize=8,
                ha="center",
            )
        if t.hitch == "three_point":
            # The steered wheels point along phi_i = theta_i + mu (theta_{i+1} - theta_i).
            nxt = poses[i + 1, 2] if i + 1 < train.n_vehicles else poses[i, 2]
            phi = poses[i, 2] + t.steering_gain * (nxt - poses[i, 2])
            d = 0.35 * np.array([math.cos(phi), math.sin(phi)])
            ax.annotate("", axle + d, axle - d, arrowprops={"arrowstyle": "->", "color": "k"})


def hitch_figure(out: Path, stamp: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    specs = [
        ("off_axle", "off-axle: hitch D behind the axle", "tugger3.yaml"),
        ("on_axle", "on-axle: hitch at the axle (D = 0)", "onaxle6.yaml"),
        ("three_point", "three-point: hitch at the axle, wheels steered", "threepoint3.yaml"),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(13, 8.5))
    for col, (_hitch, title, name) in enumerate(specs):
        train = load_train(EXAMPLES / name)
        n = min(2, len(train.trailers))
        short = load_train(
            {
                "tractor": {
                    "kind": "car",
                    "min_turning_radius": 1.0,
                    "front": 0.6,
                    "rear": 0.2,
                    "width": 0.6,
                },
                "trailers": train_to_mapping(train)["trailers"][:n],
            }
        )
        yaws = np.array([0.45, 0.0][:n])
        poses = chain_positions(np.array([0.0, 0.0, 0.8]), yaws, short)
        ax = axes[0, col]
        _draw_train(ax, short, poses, label_links=True)
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x (m)")
        # The same example train on a 3 m circle, at its steady state.
        ax = axes[1, col]
        radius = 3.0
        states = steady_state(train, radius)
        theta0 = math.pi / 2
        yaw = theta0
        trailer_yaws = []
        for s in states:
            yaw -= s.hitch_angle
            trailer_yaws.append(yaw)
        poses = chain_positions(np.array([radius, 0.0, theta0]), np.array(trailer_yaws), train)
        circle = np.linspace(0, 2 * math.pi, 200)
        ax.plot(
            radius * np.cos(circle), radius * np.sin(circle), "--", color="grey", lw=1, label="tractor path"
        )
        _draw_train(ax, train, poses, label_links=False)
        off = ", ".join(f"{s.offtracking:.2f}" for s in states)
        ax.set_title(f"{name} on R = 3 m: off-tracking {off} m", fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    fig.suptitle("Hitch types (x: hitch point, dot: axle centre, the vehicle's reference point)")
    fig.text(0.99, 0.005, stamp, ha="right", fontsize=7, color="grey")
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Description": stamp})
    plt.close(fig)


def speed_figure(out: Path, stamp: str) -> None:
    """The README's demo mission: curvature of the Dubins path and of the CC drive, and the speed profile."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from trailerplan import load_map, plan

    m = load_map("demo-warehouse")
    train = load_train(EXAMPLES / "tugger3.yaml")
    kw = {"start": (6.0, 4.0, 0.0), "goal": (19.75, 19.5, math.pi / 2), "straight_train": True, "seed": 2}
    cc = plan(m, train, **kw)
    dubins = plan(m, train, smooth_curvature=False, **kw)
    drive = train.tractor.drive
    fig, (ax_k, ax_v) = plt.subplots(2, 1, figsize=(9, 6.5))
    for p, label, style in ((dubins, "Dubins path (planner)", "-"), (cc, "continuous-curvature drive", "-")):
        d = np.diff(p.poses[:, 0, :2], axis=0)
        ds = np.hypot(d[:, 0], d[:, 1])
        kappa = np.diff(np.unwrap(p.poses[:, 0, 2])) / ds
        ax_k.plot(p.s[1:], kappa, style, lw=1.2 if p is cc else 0.8, label=label)
    ax_k.set_ylabel("tractor curvature κ (1/m)")
    ax_k.set_xlabel("s (m)")
    ax_k.set_title(f"|dκ/ds| ≤ {drive.max_curvature_rate:g} 1/m² (max_curvature_rate)", fontsize=9)
    ax_k.legend(fontsize=8)
    ax_k.grid(alpha=0.3)
    ax_v.plot(cc.t, cc.v, color="tab:green", label="tractor speed v")
    ax_v.axhline(drive.max_speed, color="grey", ls=":", lw=1, label=f"max_speed {drive.max_speed:g} m/s")
    ax_v.set_xlabel("t (s from departure)")
    ax_v.set_ylabel("v (m/s)")
    ax_v.set_title(
        f"{cc.metrics['length_m']:.1f} m in {cc.metrics['duration_s']:.1f} s; accel ≤ {drive.max_accel:g}, "
        f"decel ≤ {drive.max_decel:g} m/s², v²κ ≤ {drive.max_lateral_accel:g} m/s² for every vehicle",
        fontsize=9,
    )
    ax_v.legend(fontsize=8, loc="lower center")
    ax_v.grid(alpha=0.3)
    fig.text(0.99, 0.005, stamp, ha="right", fontsize=7, color="grey")
    fig.tight_layout()
    fig.savefig(out, dpi=110, metadata={"Description": stamp})
    plt.close(fig)


def main() -> int:
    out = HERE / "figures"
    out.mkdir(exist_ok=True)
    hitch_figure(out / "hitch-types.png", _stamp())
    print(out / "hitch-types.png")
    speed_figure(out / "speed-profile.png", _stamp())
    print(out / "speed-profile.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
