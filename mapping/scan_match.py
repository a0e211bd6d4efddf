"""Scan-to-map matching: a likelihood field, a correlative search over (x, y, θ), and a refinement.

The field is the map's walls blurred into a score in [0, 1] per cell,
``exp(-d² / 2σ²)`` with ``d`` the distance to the nearest occupied cell (a
distance transform), as in the likelihood-field sensor model of Probabilistic
Robotics (6.4). A pose's score is the mean field value under the scan's end
points. The search tries every turn in a window and every whole-cell shift in
a window around a prior pose (Olson's correlative matching), as Cartographer's
local matcher does. Small windows are scored in full (:func:`exhaustive_search`);
in large ones :func:`branch_and_bound_search` gets the same best pose with
multi-level branch and bound over fields whose cells hold the maximum of the
fine cells they cover (upper bounds, so no better pose is ever pruned). The winner is then
refined off the lattice by Gauss-Newton on the bilinearly interpolated field,
as Hector SLAM does. Points are ``(N, 2)`` arrays in the robot frame, metres.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from mapping.grid import GridSpec, Pose2

#: The correlative search scores the field in these units (so its sums are exact integers).
FIELD_UNITS = 1 << 16
#: The field's distances are taken to this fraction of a cell.
DISTANCE_STEPS = 16


@dataclass(frozen=True, eq=False)
class LikelihoodField:
    """A score in [0, 1] per cell of an axis-aligned grid, highest on the walls.

    ``values`` is float32 ``(H, W)`` on ``spec`` (whose origin must not be turned).
    ``counts`` is the same field in whole units of 1/:data:`FIELD_UNITS` (int32),
    for the correlative search: sums of whole numbers are exact in any order, so a
    search's scores, and so its choices, are the same bytes on every machine and
    every run, whatever the SIMD path or the memory alignment numpy's float sums take.
    Left out, it is computed from ``values``.
    """

    values: np.ndarray
    spec: GridSpec
    counts: np.ndarray = dataclasses.field(default=None, repr=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.values.shape != self.spec.shape:
            raise ValueError(f"field shape {self.values.shape} differs from its spec's {self.spec.shape}")
        if self.spec.origin.yaw != 0.0:
            raise ValueError(f"a likelihood field's grid must be axis-aligned, got {self.spec.origin=}")
        if self.counts is None:
            object.__setattr__(self, "counts", np.rint(self.values * FIELD_UNITS).astype(np.int32))
        elif self.counts.shape != self.values.shape or self.counts.dtype != np.int32:
            raise ValueError(
                f"counts must be int32 {self.values.shape}, got {self.counts.dtype} {self.counts.shape}"
            )

    @classmethod
    def from_occupied(cls, occupied: np.ndarray, spec: GridSpec, sigma_m: float) -> LikelihoodField:
        """The field of an occupied-cell mask: ``exp(-d² / 2σ²)``, ``d`` the distance to a wall.

        The Gaussian is read from a table at 1/:data:`DISTANCE_STEPS` cell of distance,
        made with Python's ``math.exp``: the same values everywhere, unlike a SIMD
        exponential whose last bit can depend on where an array lies in memory.
        """
        if not sigma_m > 0:
            raise ValueError(f"sigma_m must be > 0, got {sigma_m=}")
        if not occupied.any():
            return cls(np.zeros(spec.shape, np.float32), spec)
        d_cells = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        n, table, counts = _gauss_table(spec.resolution_m, sigma_m)
        if counts is not None:  # steps fit a byte: OpenCV rounds (half to even, as np.rint), clips, looks up
            q = cv2.min(cv2.convertScaleAbs(d_cells, alpha=DISTANCE_STEPS), n)
            return cls(cv2.LUT(q, table), spec, cv2.LUT(q, counts))
        q = np.minimum(np.rint(d_cells * DISTANCE_STEPS), n).astype(np.int32)
        return cls(table[q], spec)

    def sample(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bilinear field values at world points ``(x_m, y_m)`` and the gradient's x and y parts, per metre.

        Points off the grid score 0 with a zero gradient.
        """
        ox, oy, _ = self.spec.origin
        res = self.spec.resolution_m
        row = (y_m - oy) / res - 0.5  # cell centres on the integer lattice
        col = (x_m - ox) / res - 0.5
        r0, c0 = np.floor(row), np.floor(col)
        fr, fc = row - r0, col - c0
        r0, c0 = r0.astype(np.int64), c0.astype(np.int64)
        h, w = self.values.shape
        inside = (r0 >= 0) & (c0 >= 0) & (r0 < h - 1) & (c0 < w - 1)
        at = np.where(inside, r0 * w + c0, 0)
        v = self.values.ravel()
        v00, v01, v10, v11 = v[at], v[at + 1], v[at + w], v[at + w + 1]
        gr, gc = 1 - fr, 1 - fc
        val = gr * (gc * v00 + fc * v01) + fr * (gc * v10 + fc * v11)
        d_dc = gr * (v01 - v00) + fr * (v11 - v10)
        d_dr = gc * (v10 - v00) + fc * (v11 - v01)
        val, gx, gy = (np.where(inside, a, 0.0) for a in (val, d_dc / res, d_dr / res))
        return val, gx, gy


@functools.lru_cache(maxsize=16)
def _gauss_table(resolution_m: float, sigma_m: float) -> tuple[int, np.ndarray, np.ndarray | None]:
    """``(n, table, counts)``: the field's Gaussian at each 1/:data:`DISTANCE_STEPS` cell, 0 from step ``n``.

    Made once per (resolution, sigma), with Python's ``math.exp``. When the steps fit a byte the
    table is padded to 256 entries for ``cv2.LUT`` and ``counts`` holds its values in field
    units; else ``counts`` is None. Read-only, since every field shares them.
    """
    step_m = resolution_m / DISTANCE_STEPS
    n = int(math.ceil(5 * sigma_m / step_m)) + 1  # beyond 5 sigma the field is 0 (< 4e-6)
    gauss = [math.exp(-((i * step_m) ** 2) / (2 * sigma_m**2)) for i in range(n)]
    table = np.array(gauss + [0.0], np.float32)
    counts = None
    if n < 255:
        table = np.concatenate([table, np.zeros(255 - n, np.float32)])
        counts = np.rint(table * FIELD_UNITS).astype(np.int32)
        counts.flags.writeable = False
    table.flags.writeable = False
    return n, table, counts


@dataclass(frozen=True)
class Match:
    """The best pose found, its score (mean field value under the points), and whether it was refined."""

    pose: Pose2
    score: float


def _turns(window_rad: float, step_rad: float) -> np.ndarray:
    k = int(math.floor(window_rad / step_rad + 1e-9))
    return np.arange(-k, k + 1) * step_rad


def _lattice(
    field: LikelihoodField, points: np.ndarray, prior: Pose2, turns: np.ndarray, reach: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each turn's points as integer cells ``(rows, cols)`` ``(T, N)`` of the field's counts, at the prior.

    Returns the rows, the columns and the counts they index. Shifting the pose by
    whole cells shifts every index by the same, by at most ``reach`` each way.
    When some point comes that close to the field's edge, the counts are
    zero-padded, and a point so far off that a shift could leave the padded
    array is moved to a padding cell from which every shift stays in the padding
    (it scores 0, as it would). Otherwise the counts are used as they are.
    """
    theta = prior.yaw + turns  # (T,)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    wx = prior.x + c * points[None, :, 0] - s * points[None, :, 1]  # (T, N)
    wy = prior.y + s * points[None, :, 0] + c * points[None, :, 1]
    ox, oy, _ = field.spec.origin
    res = field.spec.resolution_m
    rows = np.floor((wy - oy) / res).astype(np.int64)  # cell (r, c) spans [c, c + 1) x [r, r + 1) cells
    cols = np.floor((wx - ox) / res).astype(np.int64)
    counts = field.counts
    h, w = counts.shape
    if rows.min() >= reach and cols.min() >= reach and rows.max() < h - reach and cols.max() < w - reach:
        return rows, cols, counts
    pad = 2 * reach + 1
    rows += pad
    cols += pad
    padded = cv2.copyMakeBorder(counts, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
    h, w = padded.shape
    far = (rows < reach) | (cols < reach) | (rows >= h - reach) | (cols >= w - reach)
    rows[far] = reach
    cols[far] = reach
    return rows, cols, padded


def _pose(prior: Pose2, turn: float, di: int, dj: int, res: float) -> Pose2:
    return Pose2(prior.x + dj * res, prior.y + di * res, float(math.remainder(prior.yaw + turn, 2 * math.pi)))


def _motion_costs(motion_cost: float, n_points: int, k: int, n_turns: int) -> tuple[np.ndarray, np.ndarray]:
    """Whole-number costs, in the searches' summed units, of a shift's and a turn's distance from the prior.

    ``cost(turn, di, dj) = shift[di] + shift[dj] + turn_cost[turn]``: ``motion_cost``
    times the squared shift and turn, each as a share of its window (so a pose in
    the window's corner costs ``3 * motion_cost`` of the mean field). As in
    Cartographer's real-time correlative matcher, this keeps a scan that fits
    equally well along a corridor at the prior instead of at a window edge.
    Index ``di + k`` of ``shift`` is shift ``di``; ``turn_cost`` is per turn index.
    """
    scale = motion_cost * FIELD_UNITS * n_points
    half = (n_turns - 1) // 2
    shift = np.rint(scale * (np.arange(-k, k + 1) / max(k, 1)) ** 2)
    turn = np.rint(scale * ((np.arange(n_turns) - half) / max(half, 1)) ** 2)
    return shift, turn


#: The exhaustive search gathers at most about this many cells at once (so a wide window stays in memory).
_GATHER_CHUNK = 1 << 20


def exhaustive_search(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
    motion_cost: float = 0.0,
) -> Match:
    """Every turn and every whole-cell shift in the windows, scored in full.

    The reference that :func:`branch_and_bound_search` must agree with, and the
    faster of the two in small windows. Each turn's points are flat indices into
    the field's counts (:func:`_lattice`), and a shift adds one offset to all of
    them, so a window is one gather and one sum (a few, in a wide one). Ties go to the
    first pose in (turn, row, column) order.
    """
    res = field.spec.resolution_m
    k = int(math.floor(xy_window_m / res + 1e-9))
    turns = _turns(turn_window_rad, turn_step_rad)
    rows, cols, counts = _lattice(field, points, prior, turns, k)
    w = counts.shape[1]
    shifts = np.arange(-k, k + 1)
    offsets = (shifts[:, None] * w + shifts[None, :]).ravel()  # (S * S,), rows major
    flat = rows * w + cols  # (T, N)
    cells = counts.ravel()
    turns_per_gather = max(1, _GATHER_CHUNK // (len(offsets) * max(len(points), 1)))
    scores = np.concatenate(
        [
            cells[flat[t : t + turns_per_gather, None, :] + offsets[None, :, None]].sum(axis=-1)
            for t in range(0, len(turns), turns_per_gather)
        ]
    )  # (T, S * S)
    shift_cost, turn_cost = _motion_costs(motion_cost, len(points), k, len(turns))
    cost = turn_cost[:, None] + (shift_cost[:, None] + shift_cost[None, :]).ravel()[None, :]
    t, ij = np.unravel_index(int(np.argmax(scores - cost)), scores.shape)
    i, j = divmod(int(ij), len(shifts))
    return Match(
        _pose(prior, float(turns[t]), int(shifts[i]), int(shifts[j]), res),
        float(scores[t, ij]) / (FIELD_UNITS * len(points)),
    )


def search_reference(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
    motion_cost: float = 0.0,
) -> Match:
    """One pose at a time: the slow, obvious reference for :func:`exhaustive_search` (and so for
    :func:`branch_and_bound_search`), and the baseline they are timed against.

    Each pose's points are looked up in the field's counts, those off the field scoring 0; the
    first best pose in (turn, row, column) order wins.
    """
    res = field.spec.resolution_m
    ox, oy, _ = field.spec.origin
    k = int(math.floor(xy_window_m / res + 1e-9))
    turns = _turns(turn_window_rad, turn_step_rad)
    shift_cost, turn_cost = _motion_costs(motion_cost, len(points), k, len(turns))
    theta = prior.yaw + turns  # the same trigonometry as the lattice's, so the same cells
    cos, sin = np.cos(theta), np.sin(theta)
    h, w = field.counts.shape
    best = None
    for t in range(len(turns)):
        wx = prior.x + cos[t] * points[:, 0] - sin[t] * points[:, 1]
        wy = prior.y + sin[t] * points[:, 0] + cos[t] * points[:, 1]
        rows0 = np.floor((wy - oy) / res).astype(np.int64)
        cols0 = np.floor((wx - ox) / res).astype(np.int64)
        for di in range(-k, k + 1):
            for dj in range(-k, k + 1):
                r, c = rows0 + di, cols0 + dj
                inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
                score = int(field.counts[r[inside], c[inside]].sum(dtype=np.int64))
                value = score - (turn_cost[t] + shift_cost[di + k] + shift_cost[dj + k])
                if best is None or value > best[0]:
                    best = (value, score, t, di, dj)
    _, score, t, di, dj = best
    return Match(_pose(prior, float(turns[t]), di, dj, res), score / (FIELD_UNITS * len(points)))


#: The branch and bound's coarsest blocks are at most ``2**TOP_LEVEL`` cells a side (fastest on office scans).
TOP_LEVEL = 4


def _pyramid(counts: np.ndarray, levels: int) -> list[np.ndarray]:
    """Per level ``l``, ``upper[l][r, c]`` = the maximum of ``counts[r : r + 2**l, c : c + 2**l]``.

    float32 holds the field's whole-number counts exactly (they are below 2**24);
    cells past the array's end count as 0.
    """
    base = counts.astype(np.float32)
    return [base] + [
        cv2.dilate(
            base,
            np.ones((1 << level, 1 << level), np.uint8),
            anchor=(0, 0),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        for level in range(1, levels + 1)
    ]


def window_poses(
    resolution_m: float, xy_window_m: float, turn_window_rad: float, turn_step_rad: float
) -> int:
    """How many poses a search window holds: its turns times its whole-cell shifts."""
    k = int(math.floor(xy_window_m / resolution_m + 1e-9))
    return len(_turns(turn_window_rad, turn_step_rad)) * (2 * k + 1) ** 2


#: Windows of at most this many (pose, point) pairs are searched exhaustively: below it, branch and
#: bound's fixed costs (its pyramid of fields, a gather per level) outweigh what it prunes.
EXHAUSTIVE_MAX_PAIRS = 500_000


def chosen_search(
    resolution_m: float, n_points: int, xy_window_m: float, turn_window_rad: float, turn_step_rad: float
) -> Callable[..., Match]:
    """The search :func:`correlative_search` uses for a window: exhaustive up to
    :data:`EXHAUSTIVE_MAX_PAIRS` (pose, point) pairs, branch and bound beyond."""
    poses = window_poses(resolution_m, xy_window_m, turn_window_rad, turn_step_rad)
    return exhaustive_search if poses * n_points <= EXHAUSTIVE_MAX_PAIRS else branch_and_bound_search


def correlative_search(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
    motion_cost: float = 0.0,
) -> Match:
    """The best turn and whole-cell shift in the windows: :func:`exhaustive_search`'s pose and score.

    Small windows (the front end's) are searched exhaustively and large ones (a
    loop closure's) by :func:`branch_and_bound_search`; both give the same match.
    """
    search = chosen_search(field.spec.resolution_m, len(points), xy_window_m, turn_window_rad, turn_step_rad)
    return search(
        field,
        points,
        prior,
        xy_window_m=xy_window_m,
        turn_window_rad=turn_window_rad,
        turn_step_rad=turn_step_rad,
        motion_cost=motion_cost,
    )


def branch_and_bound_search(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
    motion_cost: float = 0.0,
) -> Match:
    """The best turn and whole-cell shift in the windows, by branch and bound (the same as exhaustive).

    Multi-level branch and bound, as in Cartographer's loop closure (Hess et al.
    2016), swept a level at a time so that each level is one vectorised
    gather. A node is a turn and a ``2**l`` x ``2**l`` block of shifts; its bound
    scores the points on a field whose cells hold the maximum over the block's
    shifts (:func:`_pyramid`), so it is never below any shift in it. A greedy
    descent from the best node of each level gives a real score to prune
    against; a node survives only if its bound beats the best score found, or
    ties it and could hold a pose earlier in the exhaustive search's order (turn, row,
    column), which is how ties are broken. With a ``motion_cost``
    (:func:`_motion_costs`) a pose's value is its score less its cost, and a
    node's bound less the smallest cost of any pose in it.
    """
    res = field.spec.resolution_m
    k = int(math.floor(xy_window_m / res + 1e-9))
    n_side = 2 * k + 1
    levels = min(max(0, (n_side - 1).bit_length() - 2), TOP_LEVEL)  # top blocks: a quarter of a side at most
    turns = _turns(turn_window_rad, turn_step_rad)
    rows, cols, counts = _lattice(field, points, prior, turns, k + (1 << levels))
    upper = _pyramid(counts, levels)
    shift_cost, turn_cost = _motion_costs(motion_cost, len(points), k, len(turns))

    def least_cost(level: int, first: np.ndarray) -> np.ndarray:
        """The smallest shift cost in ``[first, first + 2**level)``: at the shift nearest 0."""
        nearest = np.clip(0, first, np.minimum(first + (1 << level) - 1, k))
        return shift_cost[nearest + k]

    def bounds(level: int, t: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        raw = upper[level][rows[t] + i[:, None], cols[t] + j[:, None]].sum(axis=-1, dtype=np.float64)
        return raw - turn_cost[t] - least_cost(level, i) - least_cost(level, j)

    def key(t: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return (t * n_side + (i + k)) * n_side + (j + k)  # a node's first pose, in the exhaustive order

    def children(level: int, t: np.ndarray, i: np.ndarray, j: np.ndarray):
        h = 1 << (level - 1)
        ct = np.repeat(t, 4)
        ci = (i[:, None] + np.array([0, 0, h, h])).ravel()
        cj = (j[:, None] + np.array([0, h, 0, h])).ravel()
        inside = (ci <= k) & (cj <= k)
        return ct[inside], ci[inside], cj[inside]

    def first_best(b: np.ndarray, keys: np.ndarray) -> int:
        top = np.flatnonzero(b == b.max())
        return int(top[np.argmin(keys[top])])

    def descend(level: int, t: int, i: int, j: int) -> tuple[float, int]:
        """Greedy: the best child, down to a single pose; returns its score and key."""
        node = (np.array([t]), np.array([i]), np.array([j]))
        for lv in range(level, 0, -1):
            node = children(lv, *node)
            n = first_best(bounds(lv - 1, *node), key(*node))
            node = tuple(a[n : n + 1] for a in node)
        return float(bounds(0, *node)[0]), int(key(*node)[0])

    starts = -k + (1 << levels) * np.arange(-(-n_side >> levels))  # the top nodes' first shifts
    t, i, j = (a.ravel() for a in np.meshgrid(np.arange(len(turns)), starts, starts, indexing="ij"))
    b = bounds(levels, t, i, j)
    best_score, best_key = -1.0, -1
    for level in range(levels, -1, -1):
        keys = key(t, i, j)
        n = first_best(b, keys)
        score, cand = descend(level, int(t[n]), int(i[n]), int(j[n]))
        if score > best_score or (score == best_score and cand < best_key):
            best_score, best_key = score, cand
        if level == 0:  # single poses, whose bounds are their scores: the descent took the best
            break
        keep = (b > best_score) | ((b == best_score) & (keys < best_key))
        t, i, j = t[keep], i[keep], j[keep]
        if not len(t):
            break
        t, i, j = children(level, t, i, j)
        b = bounds(level - 1, t, i, j)
    tt, ii, jj = np.unravel_index(best_key, (len(turns), n_side, n_side))
    best_score += turn_cost[tt] + shift_cost[ii] + shift_cost[jj]  # the score without its cost
    pose = _pose(prior, float(turns[tt]), int(ii) - k, int(jj) - k, res)
    return Match(pose, best_score / (FIELD_UNITS * len(points)))


def refine(
    field: LikelihoodField, points: np.ndarray, start: Pose2, *, iterations: int, prior_weight: float = 0.0
) -> Match:
    """Gauss-Newton on ``sum (1 - F(p))²`` over (x, y, θ), from ``start``; keeps the best score seen.

    ``prior_weight`` adds ``N * prior_weight * |pose - start|²`` (metres and
    radians), as Cartographer's Ceres matcher ties its pose to the correlative
    search's: along a corridor, where the walls do not fix the position, the
    step stays put instead of following the field's noise.
    """

    px, py = points[:, 0].copy(), points[:, 1].copy()

    def score_at(pose: Pose2) -> tuple[float, np.ndarray, np.ndarray]:
        """The mean field under the points at ``pose``, the values, and their Jacobian in (x, y, θ)."""
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        val, gx, gy = field.sample(pose.x + c * px - s * py, pose.y + s * px + c * py)
        d_theta = gx * (-s * px - c * py) + gy * (c * px - s * py)
        return math.fsum(val) / len(val), val, np.column_stack([gx, gy, d_theta])  # fsum: exact everywhere

    best = start
    best_score, val, jac = score_at(start)
    pose = start
    for _ in range(iterations):
        hess = jac.T @ jac + (1e-6 + prior_weight * len(points)) * np.eye(3)
        pull = (
            prior_weight * len(points) * np.array([pose.x - start.x, pose.y - start.y, pose.yaw - start.yaw])
        )
        step = np.linalg.solve(hess, jac.T @ (1.0 - val) - pull)
        if not np.all(np.isfinite(step)) or np.abs(step).max() < 1e-6:
            break
        pose = Pose2(
            pose.x + step[0], pose.y + step[1], float(math.remainder(pose.yaw + step[2], 2 * math.pi))
        )
        score, val, jac = score_at(pose)
        if score <= best_score:
            break
        best, best_score = pose, score
    return Match(best, best_score)
