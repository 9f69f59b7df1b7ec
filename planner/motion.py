"""Tractor motions along Dubins curves, rolled out through the chain and checked for the whole train.

This is the piece every planner shares: the OMPL motion validator, the goal
test, the shortcutting and the final re-check all call :class:`MotionModel`,
so a plan is checked by the same code that built it and then once more, from
the start, as a whole.
"""

from __future__ import annotations

import itertools
import math

import numba
import numpy as np
import ompl.base as ob

from trailerplan.kinematics.rollout import rollout, subdivide
from trailerplan.kinematics.train import Train
from trailerplan.planner.collision import CollisionWorld, _apart, _exact_hit
from trailerplan.planner.dubins import _TURNS, _sample_shortest, sample_dubins
from trailerplan.planner.heuristic import Field, _all_open

__all__ = ["MIN_DUBINS_RADIUS", "MotionModel"]

# A differential tractor may turn in place: a Dubins radius this small makes
# every turn a rotation on the spot (the sampling below keeps checks dense).
MIN_DUBINS_RADIUS = 0.02
# Final paths are checked between samples too (MotionModel.verify): intervals are refined down
# to body moves of VERIFY_STEP_M (m); bodies are grown by half the move plus VERIFY_SLACK_M (m).
VERIFY_STEP_M = 0.004
VERIFY_SLACK_M = 0.002


class MotionModel:
    """Samples, rolls out and checks tractor motions for one train on one map.

    Args:
        world: The collision world (map + train).
        resolution: Largest move of any body point between two checked samples (m).
    """

    def __init__(self, world: CollisionWorld, resolution: float):
        self.world = world
        self.train: Train = world.train
        self.resolution = resolution
        self.radius = max(self.train.planning_radius, MIN_DUBINS_RADIUS)
        self.reach = self.train.tractor.body.reach
        self.dubins = ob.DubinsStateSpace(self.radius)
        xmin, ymin, xmax, ymax = world.map.extent
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, xmin)
        bounds.setLow(1, ymin)
        bounds.setHigh(0, xmax)
        bounds.setHigh(1, ymax)
        self.dubins.setBounds(bounds)
        self.dubins.setup()
        self._a = self.dubins.allocState()
        self._b = self.dubins.allocState()
        # Tractor travel per sample so that no tractor point moves more than the
        # resolution on the tightest arc; roll() checks the trailers' points.
        self.spacing = resolution / (1.0 + self.reach / self.radius)
        self.line_spacing = self.spacing if self.train.trailers else resolution
        # The samples are already this close: integrate at their spacing (one step
        # per sample keeps headings within about 1e-3 rad of the exact solution;
        # the tests re-roll plans at a fine step and compare).
        hitch = max((t.hitch_offset for t in self.train.trailers), default=0.0)
        self.rollout_step = (self.spacing + hitch * self.spacing / self.radius) * 1.01
        self.motions_checked = 0
        bodies = self.train.bodies
        self._extents = tuple(np.array([getattr(b, k) for b in bodies]) for k in ("front", "rear", "width"))
        self._grown_worlds: dict[int, CollisionWorld] = {}
        self._strict: MotionModel | None = None
        # Where the last motion verify() refused was found not free (its tractor's x, y).
        self._trouble: np.ndarray | None = None
        # The goal's obstacle heuristic, if set: motions whose tractor crosses its blocked
        # cells are refused before any rollout (planner.plan sets it).
        self.field: Field | None = None
        # One compiled pass per motion (:func:`_motion_pass`) where the rollout is the
        # closed-form tractrix and the pre-check is on; else, and when ``fused`` is set
        # False (the benches' baseline), :meth:`motion_reference`.
        self.fused = not self.train.steered and world.use_prechecks
        self._kernel_args: tuple | None = None
        self._no_field = np.zeros((1, 1))  # what the pass gets for a field when there is none (unread)

    # -- tractor curves ------------------------------------------------------------
    def length(self, a: np.ndarray, b: np.ndarray) -> float:
        """Length (m) of the shortest forward Dubins curve between two tractor poses."""
        self.dubins.copyFromReals(self._a, np.asarray(a[:3], dtype=float).tolist())
        self.dubins.copyFromReals(self._b, np.asarray(b[:3], dtype=float).tolist())
        return float(self.dubins.distance(self._a, self._b))

    def curve(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(K, 3) tractor poses along the Dubins curve from ``a`` to ``b``, both included.

        Sampled in closed form (:mod:`trailerplan.planner.dubins`, the same
        curve as OMPL's), each piece at its own spacing: arcs so that no
        tractor point moves more than the resolution. A trailer-less tractor's
        straights go at the resolution itself, since a straight moves each of
        its points by just its length; behind a tractor with trailers, which
        may still swing on a straight, they keep the arcs' spacing (coarser
        samples would only be subdivided again by :meth:`roll`).
        """
        return sample_dubins(a[:3], b[:3], self.radius, self.spacing, self.line_spacing)

    def straight(self, a: np.ndarray, distance: float) -> np.ndarray:
        """(K, 3) tractor poses driving ``distance`` metres straight ahead from ``a``."""
        n = max(1, math.ceil(distance / self.spacing))
        s = np.linspace(0.0, distance, n + 1)
        return np.column_stack([a[0] + s * math.cos(a[2]), a[1] + s * math.sin(a[2]), np.full(n + 1, a[2])])

    # -- rollout and checks ----------------------------------------------------------
    def roll(self, tractor: np.ndarray, trailer_yaws: np.ndarray) -> np.ndarray:
        """(K, N+1, 3) train poses along tractor poses, dense enough for the resolution.

        If some body point would move more than the resolution between two
        samples (a trailer swinging faster than the tractor turns), the tractor
        samples are subdivided and the rollout repeated.
        """
        poses = rollout(tractor, self.train, trailer_yaws, self.rollout_step)
        for _ in range(6):
            moved = _largest_corner_move(poses, *self._extents)
            if moved <= self.resolution:
                return poses
            tractor = subdivide(tractor, math.ceil(moved / self.resolution))
            poses = rollout(tractor, self.train, trailer_yaws, self.rollout_step)
        return poses

    def verify(self, poses: np.ndarray) -> bool:
        """Whether a whole train motion is free between its samples too, not only at them.

        Used on final paths. Between two samples a body point moves along a path
        no longer (to within the arc's sagitta) than the distance its body's
        farthest-moving corner moves, so an obstacle point inside a body midway
        lies within half that distance of the body at one of the two samples.
        An interval is therefore free when both its samples are free with every
        body grown by half its largest corner move, plus :data:`VERIFY_SLACK_M`
        for what two rollouts of one tractor path may disagree by. Intervals
        that fail are re-rolled four times finer and tried again, down to moves
        of :data:`VERIFY_STEP_M`; a motion that still fails there passes within
        a few millimetres of the map, and is refused.

        The verdict is the same whatever order the intervals are looked at in, and
        the check looks first where this model's last refusal was found
        (:class:`_Lookup`): the next share of a smoothing, or the next candidate
        path, mostly grazes the map at the same place, and is refused there
        without the rest of it being looked at.
        """
        poses = np.asarray(poses, dtype=float)
        if len(poses) < 2:
            return bool(self.world.valid(poses).all())
        step = _largest_corner_move(poses, *self._extents)
        look = _Lookup(self._grown(step / 2), poses, self._trouble)
        if step <= VERIFY_STEP_M:
            # This fine, every interval must be free: the first sample that is not refuses it.
            stuck = look.first_not_free()
            if stuck is not None:
                self._trouble = poses[stuck, 0, :2].copy()
            return stuck is None
        first = look.bad_run_near_trouble()
        if first is not None and not self._refined(poses, *first):
            return False
        bad = look.bad_intervals()
        # Runs of failing intervals, each re-rolled finer from its own first sample.
        edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(np.int8), [0]])))
        for i, j in zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True):
            if (i, j) != first and not self._refined(poses, i, j):
                return False
        return True

    def _refined(self, poses: np.ndarray, i: int, j: int) -> bool:
        """:meth:`verify` of the samples ``i..j`` re-rolled four times finer from sample ``i``."""
        piece = rollout(subdivide(poses[i : j + 1, 0], 4), self.train, poses[i, 1:, 2], self.rollout_step)
        return self.verify(piece)

    def strict(self) -> MotionModel:
        """The model with every body grown by :data:`VERIFY_SLACK_M` (2 mm) against the map.

        :meth:`verify` grows every body by that slack plus half a body-point
        move, whatever its refinement, so a sample closer to the map than the
        slack always fails the final check: a motion this model refuses could
        never have passed it. The shortcutting uses it, since a shortcut pulls
        a path tight against the obstacles. Holding shortcuts to the margin of
        the final check's first, unrefined look instead (half the resolution,
        2.7 cm) was measured: the depot's tight turn-abouts lost their
        shortcuts (best-of-K p90 1.125 against 1.073). Built once, with its
        own motion count.
        """
        if self._strict is None:
            self._strict = MotionModel(self._grown(0.0), self.resolution)
            self._strict.field = self.field
            self._strict._strict = self._strict
        return self._strict

    @property
    def all_motions(self) -> int:
        """Motions checked by this model and its :meth:`strict` twin."""
        twin = self._strict
        return self.motions_checked + (twin.motions_checked if twin is not None and twin is not self else 0)

    def _grown(self, margin: float) -> CollisionWorld:
        """The world with bodies grown by ``margin`` plus the slack, rounded up to 0.1 mm (cached)."""
        key = math.ceil((margin + VERIFY_SLACK_M) * 1e4)
        world = self._grown_worlds.get(key)
        if world is None:
            world = self._grown_worlds[key] = self.world.grown(key * 1e-4)
        return world

    def valid(self, poses: np.ndarray) -> bool:
        """Whether every train pose of a sequence is valid (stops at the first invalid one).

        Every ``_STRIDE``-th pose is checked first: a motion that fails usually
        fails over a stretch, so most rejections cost a fraction of a full check.
        Between samples is left to :meth:`verify`, on final paths: holding every
        motion of the search to it refuses too much in narrow aisles.
        """
        poses = np.asarray(poses, dtype=float)
        if len(poses) > 2 * _STRIDE and not self.world.valid(poses[::_STRIDE]).all():
            return False
        return bool(self.world.valid(poses).all())

    def motion(self, start: np.ndarray, target: np.ndarray) -> tuple[bool, np.ndarray]:
        """Roll out and check the Dubins motion from a full state to a tractor pose.

        Args:
            start: (3+N,) tractor pose and trailer headings.
            target: (3,) tractor pose (further entries are ignored).

        Returns:
            ``(valid, poses)`` with poses (K, N+1, 3); ``poses[-1]`` holds the
            trailer headings the motion ends with.

        One compiled pass samples the curve, asks the field, rolls the trailers out
        and checks the train (:func:`_motion_pass`), with the exact test in FCL's place
        for the bodies the pre-check cannot decide; the one-way rule follows here. The
        same verdicts as :meth:`motion_reference` (tests/planner/test_motion.py), and
        poses within rounding of its. A motion whose trailers need a finer rollout goes
        the reference's way from the rollout on.
        """
        if not self.fused:
            return self.motion_reference(start, target)
        self.motions_checked += 1
        if self._kernel_args is None:
            hitch, link = self.train.hitch_offsets, self.train.link_lengths
            reach = max((t.hitch_offset for t in self.train.trailers), default=0.0)
            self._kernel_args = (
                link,
                hitch,
                self.rollout_step,
                reach,
                self.resolution,
                _STRIDE,
                *self.world.pass_args(),
            )
        field = self.field
        dist, fx, fy, cell = (
            (field.dist, field.origin[0], field.origin[1], field.cell)
            if field is not None
            else (self._no_field, 0.0, 0.0, 1.0)
        )
        code, tractor, poses, ok, counts = _motion_pass(
            np.ascontiguousarray(start[:3], dtype=float),
            np.ascontiguousarray(target[:3], dtype=float),
            np.ascontiguousarray(start[3:], dtype=float),
            self.radius,
            _TURNS,
            self.spacing,
            self.line_spacing,
            field is not None,
            dist,
            fx,
            fy,
            cell,
            *self._kernel_args,
        )
        if code == _REFUSED:
            return False, poses  # none rolled out
        if code == _FINER:
            return self._checked(self.roll(tractor, start[3:]))
        world = self.world
        stats = world.stats
        looked, free, hit, exact, looked_poses = counts
        stats.bodies += int(looked)
        stats.pre_free += int(free)
        stats.pre_hit += int(hit)
        stats.exact += int(exact)
        stats.poses += int(looked_poses)
        if ok and world.has_one_way:
            ok = not world.against_one_way(poses).any()
        return bool(ok), poses

    def _checked(self, poses: np.ndarray) -> tuple[bool, np.ndarray]:
        """The reference's checks of a rolled-out motion: its last pose, then :meth:`valid`."""
        if not self.world.valid(poses[-1:])[0]:
            return False, poses
        return self.valid(poses), poses

    def motion_reference(self, start: np.ndarray, target: np.ndarray) -> tuple[bool, np.ndarray]:
        """:meth:`motion` step by step in Python, each step its own compiled kernel: the baseline.

        bench/collision.py times the two on the same motions, and the tests hold
        them to the same verdicts and poses.
        """
        self.motions_checked += 1
        tractor = self.curve(start[:3], target[:3])
        if self.field is not None and not self.field.all_open(tractor[:, :2]):
            return False, np.zeros((0, self.train.n_vehicles, 3))
        trailers = start[3:]
        # Cheap rejection first: where the motion ends.
        poses = self.roll(tractor, trailers)
        if not self.world.valid(poses[-1:])[0]:
            return False, poses
        return self.valid(poses), poses

    def warm_up(self, state: np.ndarray) -> None:
        """Build the compiled kernels a motion uses, so that the search's time limit is not spent on it.

        The first process after an install compiles them; later ones load them
        from numba's on-disk cache.
        """
        tractor = self.curve(state[:3], state[:3])
        if self.field is not None:
            self.field.all_open(tractor[:, :2])
        self.world.valid(self.roll(tractor, state[3:]))
        if self.fused:
            # The compiled motion pass, on a motion of a millimetre (counted as none).
            ahead = state[:3] + np.array([1e-3 * math.cos(state[2]), 1e-3 * math.sin(state[2]), 0.0])
            self.motion(state, ahead)
            self.motions_checked -= 1

    def state_of(self, pose: np.ndarray) -> np.ndarray:
        """(3+N,) state vector of a train pose (N+1, 3), headings wrapped (as :func:`wrap_angle`)."""
        out = np.empty(len(pose) + 2)
        out[:3] = pose[0]
        out[3:] = (pose[1:, 2] + np.pi) % (2 * np.pi) - np.pi
        return out

    def trajectory(
        self, waypoints: list[np.ndarray], trailer_yaws: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll out a whole waypoint path from the start's trailers in one piece.

        Args:
            waypoints: Tractor poses (3,) joined by Dubins curves; a waypoint
                with a fourth entry ``1.0`` is reached by driving straight.
            trailer_yaws: (N,) headings at the first waypoint.

        Returns:
            ``(poses, s, index)``: (K, N+1, 3) train poses, (K,) tractor arc
            length, and (len(waypoints),) sample index of every waypoint.
        """
        pieces = [waypoints[0][None, :3]]
        index = [0]
        for a, b in itertools.pairwise(waypoints):
            if len(b) > 3 and b[3] == 1.0:
                seg = self.straight(a[:3], float(np.hypot(b[0] - a[0], b[1] - a[1])))
            else:
                seg = self.curve(a[:3], b[:3])
            pieces.append(seg[1:])
            index.append(index[-1] + len(seg) - 1)
        tractor = np.concatenate(pieces)
        poses = self.roll(tractor, trailer_yaws)
        # roll() may have subdivided every interval by the same factor.
        factor = (len(poses) - 1) // max(1, len(tractor) - 1)
        step = np.hypot(*np.diff(poses[:, 0, :2], axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(step)])
        return poses, s, np.array(index) * factor


# Every how many samples the cheap first look at a motion checks.
_STRIDE = 8


class _Lookup:
    """Which samples of a motion are free in a (grown) world, each looked up once, when asked.

    :meth:`MotionModel.verify` asks about the samples round the last refusal's place
    first (within :data:`_NEAR_SAMPLES` samples of the one nearest it, if that is
    within :data:`_NEAR_M`), and about the rest only if it still has to.
    """

    def __init__(self, world: CollisionWorld, poses: np.ndarray, trouble: np.ndarray | None):
        self.world = world
        self.poses = poses
        k = len(poses)
        self.free = np.zeros(k, dtype=bool)
        self.known = np.zeros(k, dtype=bool)
        self.near: int | None = None
        if trouble is not None:
            gap = np.hypot(poses[:, 0, 0] - trouble[0], poses[:, 0, 1] - trouble[1])
            nearest = int(np.argmin(gap))
            self.near = nearest if gap[nearest] <= _NEAR_M else None

    def _look(self, lo: int, hi: int) -> None:
        """Look up every sample of ``lo..hi-1`` not looked up yet (one call per stretch)."""
        lo, hi = max(lo, 0), min(hi, len(self.poses))
        todo = np.flatnonzero(~self.known[lo:hi]) + lo
        if not len(todo):
            return
        cuts = np.flatnonzero(np.diff(todo) > 1) + 1
        for part in np.split(todo, cuts):
            a, b = int(part[0]), int(part[-1]) + 1
            self.free[a:b] = self.world.valid(self.poses[a:b])
            self.known[a:b] = True

    def _window(self) -> tuple[int, int]:
        assert self.near is not None
        return self.near - _NEAR_SAMPLES, self.near + _NEAR_SAMPLES + 1

    def first_not_free(self) -> int | None:
        """A sample that is not free, or ``None`` if all are.

        Round the trouble first, then every :data:`_STRIDE`-th sample (a motion that
        fails mostly fails over a stretch), then the rest :data:`_CHUNK` at a time,
        stopping as soon as one is found.
        """
        k = len(self.poses)
        if self.near is not None:
            self._look(*self._window())
        stuck = self._stuck()
        if stuck is not None:
            return stuck
        every = np.arange(0, k, _STRIDE)
        every = every[~self.known[every]]
        if len(every):
            self.free[every] = self.world.valid(self.poses[every])
            self.known[every] = True
        for lo in range(0, k, _CHUNK):
            stuck = self._stuck()
            if stuck is not None:
                return stuck
            self._look(lo, lo + _CHUNK)
        return self._stuck()

    def _stuck(self) -> int | None:
        found = np.flatnonzero(self.known & ~self.free)
        return int(found[0]) if len(found) else None

    def bad_run_near_trouble(self) -> tuple[int, int] | None:
        """The run of failing intervals nearest the trouble, as its first and last samples, if one is near."""
        if self.near is None:
            return None
        k = len(self.poses)
        lo, hi = self._window()
        self._look(lo, hi)
        lo, hi = max(lo, 0), min(hi, k)
        bad = np.flatnonzero(~(self.free[lo : hi - 1] & self.free[lo + 1 : hi])) + lo
        if not len(bad):
            return None
        first = last = int(bad[np.argmin(np.abs(bad - self.near))])  # the run's first and last interval
        # Out along the run to where the intervals are free again (interval t joins samples t, t+1).
        while first > 0:
            if not self.known[first - 1]:
                self._look(first - _NEAR_SAMPLES, first)
            if self.free[first - 1] and self.free[first]:
                break
            first -= 1
        while last < k - 2:
            if not self.known[last + 2]:
                self._look(last + 2, last + 2 + _NEAR_SAMPLES)
            if self.free[last + 1] and self.free[last + 2]:
                break
            last += 1
        return first, last + 1

    def bad_intervals(self) -> np.ndarray:
        """(K-1,) whether each interval has a sample that is not free (all samples looked up)."""
        self._look(0, len(self.poses))
        return ~(self.free[:-1] & self.free[1:])


# Samples looked up together by a final check that stops at the first sample not free; and how
# near (in samples and metres) to the last refusal's place the check of a motion looks first.
_CHUNK = 128
_NEAR_SAMPLES = 32
_NEAR_M = 1.0


@numba.njit(cache=True)
def _largest_corner_move(
    poses: np.ndarray, front: np.ndarray, rear: np.ndarray, width: np.ndarray
) -> float:  # pragma: no cover - compiled
    """Largest distance (m) any body corner moves between consecutive samples of (K, V, 3) poses.

    A rigid motion moves a body's points by an affine function of the point, so
    the largest move over the rectangle is at a corner.
    """
    best = 0.0
    n = poses.shape[1]
    if poses.shape[0] < 2:
        return best
    # Each pose's cosine and sine, computed once and kept for the next interval.
    cos_next, sin_next = np.empty(n), np.empty(n)
    for v in range(n):
        cos_next[v], sin_next[v] = math.cos(poses[0, v, 2]), math.sin(poses[0, v, 2])
    for k in range(poses.shape[0] - 1):
        for v in range(n):
            c0, s0 = cos_next[v], sin_next[v]
            c1, s1 = math.cos(poses[k + 1, v, 2]), math.sin(poses[k + 1, v, 2])
            cos_next[v], sin_next[v] = c1, s1
            dx0 = poses[k + 1, v, 0] - poses[k, v, 0]
            dy0 = poses[k + 1, v, 1] - poses[k, v, 1]
            for lx in (-rear[v], front[v]):
                for ly in (-0.5 * width[v], 0.5 * width[v]):
                    dx = dx0 + (c1 - c0) * lx - (s1 - s0) * ly
                    dy = dy0 + (s1 - s0) * lx + (c1 - c0) * ly
                    d = math.sqrt(dx * dx + dy * dy)
                    if d > best:
                        best = d
    return best


# What the compiled motion pass did: the field refused the curve; the trailers need a finer
# rollout than one step per sample (Python rolls them out); or it rolled the motion out.
_REFUSED, _FINER, _ROLLED = 0, 1, 2


@numba.njit(cache=True)
def _motion_pass(
    a: np.ndarray,
    b: np.ndarray,
    trailers: np.ndarray,
    radius: float,
    turns: np.ndarray,
    spacing: float,
    line_spacing: float,
    use_field: bool,
    dist: np.ndarray,
    fx: float,
    fy: float,
    cell: float,
    link: np.ndarray,
    hitch: np.ndarray,
    rollout_step: float,
    reach: float,
    resolution: float,
    stride: int,
    cos_limits: np.ndarray,
    pairs: np.ndarray,
    pair_reach: np.ndarray,
    bodies: np.ndarray,
    free_d: np.ndarray,
    hit_d: np.ndarray,
    grid: np.ndarray,
    verts: np.ndarray,
    nverts: np.ndarray,
    boxes: np.ndarray,
    start: np.ndarray,
    items: np.ndarray,
    buckets: np.ndarray,
    index: np.ndarray,
) -> tuple:  # pragma: no cover - compiled
    """One motion in one pass: the Dubins samples, the field, the rollout and the whole check.

    Returns ``(code, tractor, poses, ok, counts)``. The trailers roll out by the
    tractrix law one step per sample (as :func:`~trailerplan.kinematics.rollout.rollout`
    does at this spacing), carried as heading vectors: the law's half-angle form needs
    one exponential and no trigonometry, where the angle form took ten transcendental
    calls a trailer a step. The check is :meth:`CollisionWorld.valid`'s (hitch limits,
    self-overlap, the distance-field pre-check, then the exact test of
    :func:`~trailerplan.planner.collision._exact_hit` in FCL's place; the tables are
    :meth:`CollisionWorld.pass_args`), made of the last pose first, then every
    ``stride``-th, then the rest, ending at the first pose that fails: a failing
    motion mostly fails at its end or over a stretch. Headings become angles only in
    a motion that passes; a refused one's poses are empty. ``counts`` holds the bodies
    looked at, found free and hit by the pre-check, and tested exactly, then the poses
    looked at. The one-way rule is left to Python.
    """
    n = link.shape[0]
    v_count = n + 1
    counts = np.zeros(5, dtype=np.int64)
    tractor = _sample_shortest(a[0], a[1], a[2], b[0], b[1], b[2], radius, turns, spacing, line_spacing)
    k = tractor.shape[0]
    poses = np.zeros((0, v_count, 3))
    if use_field and not _all_open(dist, fx, fy, cell, np.ascontiguousarray(tractor[:, :2])):
        return _REFUSED, tractor, poses, False, counts
    # One rollout step per sample, as kinematics.rollout's substeps find it; a motion near
    # the step's bound (where the two might round apart) goes the reference's way too.
    worst = 0.0
    for i in range(k - 1):
        # The samples' headings are wrapped, so their step is within two turns: no float
        # modulo (numba's costs as much as ten multiplications).
        turn = abs(tractor[i + 1, 2] - tractor[i, 2])
        if turn > math.pi:
            turn = 2 * math.pi - turn
        move = math.hypot(tractor[i + 1, 0] - tractor[i, 0], tractor[i + 1, 1] - tractor[i, 1])
        worst = max(worst, move + turn * reach)
    if worst > rollout_step * (1.0 - 1e-6):
        return _FINER, tractor, poses, False, counts
    resolution2 = resolution * resolution
    poses = np.empty((k, v_count, 3))
    cos_v = np.empty((k, v_count))
    sin_v = np.empty((k, v_count))
    hx = np.empty(n)
    hy = np.empty(n)
    for kk in range(k):
        px, py, yaw = tractor[kk, 0], tractor[kk, 1], tractor[kk, 2]
        c, s = math.cos(yaw), math.sin(yaw)
        poses[kk, 0, 0], poses[kk, 0, 1] = px, py
        cos_v[kk, 0], sin_v[kk, 0] = c, s
        for i in range(n):
            nhx = px - hitch[i] * c
            nhy = py - hitch[i] * s
            if kk == 0:
                ct, st = math.cos(trailers[i]), math.sin(trailers[i])
            else:
                ct, st = cos_v[kk - 1, i + 1], sin_v[kk - 1, i + 1]
                cx, cy = nhx - hx[i], nhy - hy[i]
                d = math.sqrt(cx * cx + cy * cy)
                if d > 0.0:
                    inv = 1.0 / d
                    ux, uy = cx * inv, cy * inv
                    # psi, the trailer's heading off the chord: tan(psi/2) shrinks by
                    # e = exp(-d/L), and cos and sin of the new psi follow without angles.
                    cp, sp = ct * ux + st * uy, st * ux - ct * uy
                    e = math.exp(-d / link[i])
                    p_, q_ = 1.0 + cp, (1.0 - cp) * e * e
                    inv = 1.0 / (p_ + q_)
                    cn, sn = (p_ - q_) * inv, 2.0 * sp * e * inv
                    ct, st = ux * cn - uy * sn, uy * cn + ux * sn
            hx[i], hy[i] = nhx, nhy
            px, py = nhx - link[i] * ct, nhy - link[i] * st
            c, s = ct, st
            poses[kk, i + 1, 0], poses[kk, i + 1, 1] = px, py
            cos_v[kk, i + 1], sin_v[kk, i + 1] = ct, st
        if kk > 0:
            # The largest move of any body corner since the last sample (a rigid motion
            # moves a body's points by an affine map, so the largest is at a corner).
            for v in range(v_count):
                dc = cos_v[kk, v] - cos_v[kk - 1, v]
                ds = sin_v[kk, v] - sin_v[kk - 1, v]
                dx0 = poses[kk, v, 0] - poses[kk - 1, v, 0]
                dy0 = poses[kk, v, 1] - poses[kk - 1, v, 1]
                for lx in (-bodies[v, 11], bodies[v, 10]):
                    for ly in (-bodies[v, 12], bodies[v, 12]):
                        dx = dx0 + dc * lx - ds * ly
                        dy = dy0 + ds * lx + dc * ly
                        if dx * dx + dy * dy > resolution2:
                            return _FINER, tractor, poses[:0], False, counts
    # The order poses are looked at: the last, then every stride-th (a long motion), then the rest.
    order = np.empty(k, dtype=np.int64)
    order[0] = k - 1
    m = 1
    long = k > 2 * stride
    for phase in range(2):
        for kk in range(k - 1):
            if (phase == 0) == (long and kk % stride == 0):
                order[m] = kk
                m += 1
    centres = np.empty((v_count, 2))
    corners = np.empty((v_count, 4, 2))
    half_diag = grid[3]
    # Each pose's check written out here, not called: a compiled call that takes arrays
    # costs their reference counts, more than the check of a body on open floor.
    for at in order:
        i = int(at)
        counts[4] += 1
        for j in range(v_count - 1):
            if cos_v[i, j] * cos_v[i, j + 1] + sin_v[i, j] * sin_v[i, j + 1] < cos_limits[j]:
                return _ROLLED, tractor, poses[:0], False, counts
        for j in range(v_count):
            centres[j, 0] = poses[i, j, 0] + bodies[j, 0] * cos_v[i, j]
            centres[j, 1] = poses[i, j, 1] + bodies[j, 0] * sin_v[i, j]
        for p in range(pairs.shape[0]):
            pa, pb = pairs[p, 0], pairs[p, 1]
            if math.hypot(centres[pa, 0] - centres[pb, 0], centres[pa, 1] - centres[pb, 1]) > pair_reach[p]:
                continue
            for j in (pa, pb):
                c, s = cos_v[i, j], sin_v[i, j]
                fr, re, hw = bodies[j, 10], bodies[j, 11], bodies[j, 12]
                for q in range(4):
                    lx = fr if q == 1 or q == 2 else -re
                    ly = hw if q >= 2 else -hw
                    corners[j, q, 0] = poses[i, j, 0] + c * lx - s * ly
                    corners[j, q, 1] = poses[i, j, 1] + s * lx + c * ly
            if not _apart(corners, pa, pb):
                return _ROLLED, tractor, poses[:0], False, counts
        # Each body's pre-check as collision._classify_body's, then the exact test if undecided.
        for j in range(v_count):
            c, s = cos_v[i, j], sin_v[i, j]
            x, y = centres[j, 0], centres[j, 1]
            counts[0] += 1
            d = _field_at(x, y, free_d, grid)
            if d < 0.0 or (
                d - 2 * half_diag <= bodies[j, 1] and _field_at(x, y, hit_d, grid) + half_diag < bodies[j, 2]
            ):
                counts[2] += 1
                return _ROLLED, tractor, poses[:0], False, counts
            if d - 2 * half_diag > bodies[j, 1]:
                counts[1] += 1
                continue
            al, hr = bodies[j, 3], bodies[j, 4]
            if (
                _field_at(x + al * c, y + al * s, free_d, grid) - 2 * half_diag > hr
                and _field_at(x - al * c, y - al * s, free_d, grid) - 2 * half_diag > hr
            ):
                counts[1] += 1
                continue
            sl, sw, nr = bodies[j, 5], bodies[j, 6], bodies[j, 7]
            free = True
            for u in range(-1, 2):
                for w in range(-1, 2):
                    px = x + u * sl * c - w * sw * s
                    py = y + u * sl * s + w * sw * c
                    if not _field_at(px, py, free_d, grid) - 2 * half_diag > nr:
                        free = False
                        break
                if not free:
                    break
            if free:
                counts[1] += 1
                continue
            counts[3] += 1
            if _exact_hit(
                bodies[j, 8], bodies[j, 9], x, y, c, s, verts, nverts, boxes, start, items, buckets, index
            ):  # fmt: skip
                return _ROLLED, tractor, poses[:0], False, counts
    # Headings as angles only for a motion that passed: the one whose poses are used.
    for kk in range(k):
        poses[kk, 0, 2] = tractor[kk, 2]  # wrapped to [-pi, pi) as sampled
        for v in range(1, v_count):
            t = math.atan2(sin_v[kk, v], cos_v[kk, v])
            poses[kk, v, 2] = t - 2 * math.pi if t >= math.pi else t  # [-pi, pi), as rollout gives
    return _ROLLED, tractor, poses, True, counts


@numba.njit(cache=True)
def _field_at(
    x: float, y: float, field_: np.ndarray, grid: np.ndarray
) -> float:  # pragma: no cover - compiled
    """A padded distance field's value at a point; -1 off the map (no disc is clear there)."""
    h, w = field_.shape
    # floor of a product, not //: numba's float floor division costs ten times as much.
    col = math.floor((x - grid[0]) * grid[2]) + 1
    row = math.floor((y - grid[1]) * grid[2]) + 1
    if row < 1 or row > h - 2 or col < 1 or col > w - 2:
        return -1.0
    return field_[row, col]
