"""Controllers: frontier exploration on the robot's own map, and a random walk.

A controller sees only what a real robot has: its estimated pose, its own map
(log-odds in its map frame) and its latest scan. It returns a velocity command
``(v m/s, w rad/s)``. The frontier controller plans on a coarse copy of the map
(about 0.2 m cells, occupied if any fine cell is, obstacles inflated by the
robot's radius), picks the nearest sizeable frontier by breadth-first distance,
follows the path with a pure-pursuit rule and leaves it when the scan shows an
obstacle ahead.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np

from mapping import GridSpec, Pose2, wrap_angle

PLAN_CELL_M = 0.2
#: The robot starts planning from traversable blocks within this many of its own.
_START_REACH = 3
#: A frontier cell's cost is its wavefront distance less this weight times its frontier's size, capped.
_SIZE_WEIGHT, _SIZE_CAP = 2.0, 10
_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


class ReactiveMixin:
    """Obstacle avoidance shared by both controllers: the scan's closest return ahead."""

    v_max = 0.5
    w_max = 1.5

    def _front_clearance(self, ranges: np.ndarray, angles: np.ndarray, half_width_m: float) -> float:
        """Distance along the heading to the third-closest return in a corridor of the robot's width.

        The third, not the first, so that a stray spurious return does not stop the robot.
        """
        r = np.where(np.isfinite(ranges), ranges, 0.0)
        fwd = r * np.cos(angles)
        lat = np.abs(r * np.sin(angles))
        ok = np.isfinite(ranges) & (fwd > 0) & (lat < half_width_m)
        d = fwd[ok]
        if d.size < 3:
            return math.inf
        return float(np.partition(d, 2)[2])

    def _free_side(self, ranges: np.ndarray, angles: np.ndarray) -> float:
        r = np.where(np.isfinite(ranges), ranges, 10.0)
        left = r[(angles > 0.3) & (angles < 2.0)]
        right = r[(angles < -0.3) & (angles > -2.0)]
        lm = float(np.median(left)) if left.size else 0.0
        rm = float(np.median(right)) if right.size else 0.0
        return 1.0 if lm >= rm else -1.0


class RandomWalk(ReactiveMixin):
    """Drive straight; at an obstacle, turn towards the more open side for a random while."""

    def __init__(self, rng: np.random.Generator, robot_radius_m: float) -> None:
        self.rng = rng
        self.radius = robot_radius_m
        self.turn_until = -1.0
        self.turn_dir = 1.0

    def command(
        self,
        t_s: float,
        est: Pose2,
        logodds: np.ndarray,
        spec: GridSpec,
        ranges: np.ndarray,
        angles: np.ndarray,
    ) -> tuple[float, float]:
        if t_s < self.turn_until:
            return 0.0, self.turn_dir * self.w_max
        clear = self._front_clearance(ranges, angles, self.radius + 0.05)
        if clear < self.radius + 0.35:
            self.turn_dir = self._free_side(ranges, angles)
            self.turn_until = t_s + float(self.rng.uniform(0.4, 2.0))
            return 0.0, self.turn_dir * self.w_max
        wobble = float(self.rng.normal(0.0, 0.3))
        return min(self.v_max, 0.3 + 0.5 * (clear - self.radius)), wobble


class FrontierExplorer(ReactiveMixin):
    """Nearest-frontier exploration with replanning every ``replan_s`` or when the path is done."""

    def __init__(self, rng: np.random.Generator, robot_radius_m: float, *, replan_s: float = 3.0) -> None:
        self.rng = rng
        self.radius = robot_radius_m
        self.replan_s = replan_s
        self.path: list[tuple[float, float]] = []
        self.next_plan = 0.0
        self.fallback = RandomWalk(rng, robot_radius_m)
        self.fallback_until = -1.0
        self.turn_until = -1.0
        self.turn_dir = 1.0
        self.progress_pose = Pose2(0.0, 0.0, 0.0)
        self.progress_t = 0.0
        self.done = False  # no frontier left

    # -- planning ---------------------------------------------------------------------
    def _coarse(self, logodds: np.ndarray, f: int, resolution_m: float):
        """Traversable and unknown planning cells of ``logodds`` (blocks of ``f`` x ``f`` fine cells)."""
        h, w = logodds.shape
        hc, wc = h // f, w // f
        fine = logodds[: hc * f, : wc * f]
        occ = _block_counts(fine > 0.6, f) > 0
        free = 2 * _block_counts(fine < -0.8, f) >= f * f  # at least half the fine cells are free
        unknown = ~occ & ~free
        inflate = max(1, math.ceil((self.radius + 0.05) / (f * resolution_m)))
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * inflate + 1, 2 * inflate + 1))
        blocked = cv2.dilate(occ.astype(np.uint8), k).astype(bool)
        return free & ~blocked, unknown

    def plan(self, est: Pose2, logodds: np.ndarray, spec: GridSpec) -> list[tuple[float, float]]:
        f = max(1, round(PLAN_CELL_M / spec.resolution_m))
        hc, wc = logodds.shape[0] // f, logodds.shape[1] // f
        r0, c0 = (int(v) for v in np.floor(spec.world_to_cell(np.array([est.x, est.y])) / f))
        if not (0 <= r0 < hc and 0 <= c0 < wc):
            return []
        # Plan on the blocks around what the map knows (and around the robot): beyond them every
        # block is unknown and untraversable, so the plan is the one on the whole map, only cheaper.
        (ra, rb), (ca, cb) = _planning_window(logodds, f, (r0, c0), reach=_START_REACH + 1)
        trav, unknown = self._coarse(logodds[ra * f : rb * f, ca * f : cb * f], f, spec.resolution_m)
        r0, c0 = r0 - ra, c0 - ca
        start = np.zeros_like(trav)
        # Start from the robot's cell, or the nearest traversable cells when it hugs a wall.
        rs = slice(max(r0 - _START_REACH, 0), r0 + _START_REACH + 1)
        cs = slice(max(c0 - _START_REACH, 0), c0 + _START_REACH + 1)
        near = trav[rs, cs]
        if trav[r0, c0]:
            start[r0, c0] = True
        elif near.any():
            start[rs, cs] = near
        else:
            return []
        nbr_unknown = cv2.dilate(unknown.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        frontier = trav & nbr_unknown & _reachable(start, trav)
        if not frontier.any():
            self.done = True
            return []
        n, lab, stats, _ = cv2.connectedComponentsWithStats(frontier.astype(np.uint8), connectivity=8)
        sizes = stats[:, cv2.CC_STAT_AREA]
        rc = np.argwhere(frontier)
        # Prefer near and large frontiers; a little noise keeps robots from ties and repeats.
        bonus = _SIZE_WEIGHT * np.minimum(sizes[lab[frontier]].astype(np.float64), _SIZE_CAP)
        noise = self.rng.uniform(0, 3.0, len(rc))

        def cost(dist: np.ndarray) -> np.ndarray:
            """The reached frontier cells' costs; the others' (still -1 in ``dist``) are infinite."""
            d = dist[rc[:, 0], rc[:, 1]].astype(np.float64)
            c = d - bonus + noise
            c[d < 2] += 1e3  # the one under the robot tells nothing new
            return np.where(d >= 0, c, np.inf)

        def settled(ring: int, dist: np.ndarray) -> bool:
            """Whether a reached cell beats every cell beyond ``ring`` (they cost ring + 1 - 20 or more)."""
            return bool(cost(dist).min() < ring + 1 - _SIZE_WEIGHT * _SIZE_CAP)

        dist = wavefront(start, trav, settled=settled)
        cost_all = cost(dist)
        gr, gc = rc[int(np.argmin(cost_all))]
        cells = np.array(backtrack(dist, int(gr), int(gc)), np.float64) + (ra, ca)
        pts = spec.cell_to_world((cells + 0.5) * f)
        return [(float(x), float(y)) for x, y in pts[::2]] + [(float(pts[-1][0]), float(pts[-1][1]))]

    # -- acting -----------------------------------------------------------------------
    def command(
        self,
        t_s: float,
        est: Pose2,
        logodds: np.ndarray,
        spec: GridSpec,
        ranges: np.ndarray,
        angles: np.ndarray,
    ) -> tuple[float, float]:
        if t_s < self.fallback_until or self.done:
            if self.done and t_s >= self.next_plan:
                self.done = False  # look again now and then: the map keeps growing
                self.next_plan = t_s + 4 * self.replan_s
                self.path = self.plan(est, logodds, spec)
            return self.fallback.command(t_s, est, logodds, spec, ranges, angles)
        if t_s < self.turn_until:
            return 0.0, self.turn_dir * self.w_max
        if t_s - self.progress_t > 4.0:
            moved = math.hypot(est.x - self.progress_pose.x, est.y - self.progress_pose.y)
            if moved < 0.2:  # stuck: wander a little, then plan again
                self.fallback_until = t_s + 3.0
                self.path = []
            self.progress_pose, self.progress_t = est, t_s
        if not self.path or t_s >= self.next_plan:
            self.path = self.plan(est, logodds, spec)
            self.next_plan = t_s + self.replan_s
            if not self.path:
                self.fallback_until = t_s + 2.0
                return self.fallback.command(t_s, est, logodds, spec, ranges, angles)
        # Drop reached waypoints; steer at the first one beyond a lookahead distance.
        while self.path and math.hypot(self.path[0][0] - est.x, self.path[0][1] - est.y) < 0.35:
            self.path.pop(0)
        if not self.path:
            self.next_plan = t_s
            return 0.0, 0.0
        tx, ty = self.path[0]
        for px, py in self.path:
            tx, ty = px, py
            if math.hypot(px - est.x, py - est.y) > 0.6:
                break
        err = wrap_angle(math.atan2(ty - est.y, tx - est.x) - est.yaw)
        w = max(-self.w_max, min(self.w_max, 2.0 * err))
        v = self.v_max * max(0.0, math.cos(err)) ** 2
        clear = self._front_clearance(ranges, angles, self.radius + 0.05)
        if clear < self.radius + 0.25 and v > 0:
            self.turn_dir = self._free_side(ranges, angles)
            self.turn_until = t_s + float(self.rng.uniform(0.3, 1.0))
            self.next_plan = self.turn_until
            return 0.0, self.turn_dir * self.w_max
        v = min(v, max(0.05, 0.8 * (clear - self.radius - 0.1)))
        return v, w


def _planning_window(
    logodds: np.ndarray, f: int, cell: tuple[int, int], *, reach: int
) -> tuple[tuple[int, int], tuple[int, int]]:
    """Block rows and columns ``[a, b)`` holding every known fine cell and ``cell`` +- ``reach`` blocks.

    One block of unknown is left around the known ones, so that a frontier on the
    window's edge still sees the unknown beyond it.
    """
    hc, wc = logodds.shape[0] // f, logodds.shape[1] // f
    x, y, w, h = cv2.boundingRect(cv2.compare(logodds, 0.0, cv2.CMP_NE))
    r, c = cell
    lo = [r - reach, c - reach]
    hi = [r + reach, c + reach]
    if w > 0 and h > 0:
        lo = [min(lo[0], y // f - 1), min(lo[1], x // f - 1)]
        hi = [max(hi[0], (y + h - 1) // f + 1), max(hi[1], (x + w - 1) // f + 1)]
    return (max(lo[0], 0), min(hi[0] + 1, hc)), (max(lo[1], 0), min(hi[1] + 1, wc))


def _block_counts(mask: np.ndarray, f: int) -> np.ndarray:
    """How many cells of each ``f`` x ``f`` block of a bool ``mask`` are set (its shape a multiple of ``f``).

    Strided sums, ``f`` + ``f`` whole-array additions: far faster than a reduction over a 4-D view.

    >>> _block_counts(np.eye(4, dtype=bool), 2).tolist()
    [[2, 0], [0, 2]]
    """
    m = mask.view(np.uint8)
    cols = m[:, 0::f].astype(np.uint16)
    for i in range(1, f):
        cols += m[:, i::f]
    out = cols[0::f].copy()
    for i in range(1, f):
        out += cols[i::f]
    return out


def wavefront(
    start: np.ndarray,
    passable: np.ndarray,
    *,
    settled: Callable[[int, np.ndarray], bool] | None = None,
    check_every: int = 4,
) -> np.ndarray:
    """Breadth-first (8-neighbour) step counts from ``start`` over ``passable``; -1 where unreachable.

    ``settled(ring, dist)``, asked every ``check_every`` rings, may stop the search
    after ring ``ring``: the cells further out then stay -1 too.
    """
    dist = np.full(start.shape, -1, np.int32)
    cur = (start & passable).astype(np.uint8)
    todo = passable.astype(np.uint8)  # passable and not reached yet
    k = np.ones((3, 3), np.uint8)
    d = 0
    while cv2.countNonZero(cur):
        dist[cur.view(bool)] = d
        if settled is not None and d % check_every == check_every - 1 and settled(d, dist):
            break
        cv2.subtract(todo, cur, dst=todo)
        cur = cv2.bitwise_and(cv2.dilate(cur, k), todo)
        d += 1
    return dist


def _reachable(start: np.ndarray, passable: np.ndarray) -> np.ndarray:
    """The cells of ``passable`` 8-connected to a passable ``start`` cell: those :func:`wavefront` reaches."""
    _, labels = cv2.connectedComponents(passable.astype(np.uint8), connectivity=8)
    keep = np.zeros(labels.max() + 1, bool)
    keep[labels[start & passable]] = True
    keep[0] = False  # the background: not passable
    return keep[labels]


def backtrack(dist: np.ndarray, r: int, c: int) -> list[tuple[int, int]]:
    """The path (start first) down the wavefront from (r, c)."""
    h, w = dist.shape
    cells = [(r, c)]
    while dist[r, c] > 0:
        for dr, dc in _NEIGHBOURS:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and dist[rr, cc] == dist[r, c] - 1:
                r, c = rr, cc
                break
        else:  # pragma: no cover - the wavefront always has a lower neighbour
            break
        cells.append((r, c))
    return cells[::-1]


CONTROLLERS = {"frontier": FrontierExplorer, "random": RandomWalk}
