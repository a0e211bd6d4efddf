"""Scan-to-map matching: a likelihood field, a correlative search over (x, y, θ), and a refinement.

The field is the map's walls blurred into a score in [0, 1] per cell,
``exp(-d² / 2σ²)`` with ``d`` the distance to the nearest occupied cell (a
distance transform), as in the likelihood-field sensor model of Probabilistic
Robotics (6.4). A pose's score is the mean field value under the scan's end
points. The search tries every turn in a window and every whole-cell shift in
a window around a prior pose (Olson's correlative matching), as Cartographer's
local matcher does; :func:`correlative_search` gets the same best pose as the
brute-force :func:`correlative_search_reference` with branch and bound over a
coarse level of the field whose cells hold the maximum of the fine cells they
cover (an upper bound, so no better pose is ever pruned). The winner is then
refined off the lattice by Gauss-Newton on the bilinearly interpolated field,
as Hector SLAM does. Points are ``(N, 2)`` arrays in the robot frame, metres.
"""

from __future__ import annotations

import math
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
    """

    values: np.ndarray
    spec: GridSpec

    def __post_init__(self) -> None:
        if self.values.shape != self.spec.shape:
            raise ValueError(f"field shape {self.values.shape} differs from its spec's {self.spec.shape}")
        if self.spec.origin.yaw != 0.0:
            raise ValueError(f"a likelihood field's grid must be axis-aligned, got {self.spec.origin=}")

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
        step_m = spec.resolution_m / DISTANCE_STEPS
        n = int(math.ceil(5 * sigma_m / step_m)) + 1  # beyond 5 sigma the field is 0 (< 4e-6)
        table = np.array(
            [math.exp(-((i * step_m) ** 2) / (2 * sigma_m**2)) for i in range(n)] + [0.0], np.float32
        )
        q = np.minimum(np.rint(d_cells * DISTANCE_STEPS), n).astype(np.int32)
        return cls(table[q], spec)

    def counts(self) -> np.ndarray:
        """The field in whole units of 1/:data:`FIELD_UNITS` (int32), for the correlative search.

        Sums of whole numbers are exact in any order, so a search's scores, and so
        its choices, are the same bytes on every machine and every run, whatever
        the SIMD path or the memory alignment numpy's float sums take.
        """
        return np.rint(self.values * FIELD_UNITS).astype(np.int32)

    def cells(self, xy_m: np.ndarray) -> np.ndarray:
        """Continuous (row, col) coordinates of world points ``(..., 2)`` (cell centres at index + 0.5)."""
        ox, oy, _ = self.spec.origin
        r = self.spec.resolution_m
        return np.stack([(xy_m[..., 1] - oy) / r, (xy_m[..., 0] - ox) / r], axis=-1)

    def sample(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear field values at world points ``(N, 2)`` and their gradients ``(N, 2)`` per metre (x, y).

        Points off the grid score 0 with a zero gradient.
        """
        rc = self.cells(xy_m) - 0.5  # cell centres on the integer lattice
        h, w = self.values.shape
        r0, c0 = np.floor(rc[:, 0]).astype(np.int64), np.floor(rc[:, 1]).astype(np.int64)
        fr, fc = rc[:, 0] - r0, rc[:, 1] - c0
        inside = (r0 >= 0) & (c0 >= 0) & (r0 < h - 1) & (c0 < w - 1)
        r0, c0 = np.where(inside, r0, 0), np.where(inside, c0, 0)
        v = self.values
        v00, v01, v10, v11 = v[r0, c0], v[r0, c0 + 1], v[r0 + 1, c0], v[r0 + 1, c0 + 1]
        val = (1 - fr) * ((1 - fc) * v00 + fc * v01) + fr * ((1 - fc) * v10 + fc * v11)
        d_dc = (1 - fr) * (v01 - v00) + fr * (v11 - v10)
        d_dr = (1 - fc) * (v10 - v00) + fc * (v11 - v01)
        grad = np.stack([d_dc, d_dr], axis=-1) / self.spec.resolution_m  # (x, y) per metre
        return np.where(inside, val, 0.0), np.where(inside[:, None], grad, 0.0)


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
) -> tuple[np.ndarray, np.ndarray]:
    """Each turn's points as integer cells of the zero-padded field at the prior shift: ``(T, N, 2)``.

    Returns the cells and the padded field. Shifting the pose by whole cells
    shifts every index by the same, by at most ``reach`` each way; a point so
    far off the field that a shift could leave the array is moved to a padding
    cell from which every shift stays in the padding (it scores 0, as it would).
    """
    theta = prior.yaw + turns  # (T,)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    wx = prior.x + c * points[None, :, 0] - s * points[None, :, 1]  # (T, N)
    wy = prior.y + s * points[None, :, 0] + c * points[None, :, 1]
    pad = 2 * reach + 1
    rc = np.floor(field.cells(np.stack([wx, wy], axis=-1))).astype(np.int64) + pad  # (T, N, 2)
    padded = np.pad(field.counts(), pad)
    h, w = padded.shape
    far = (rc[..., 0] < reach) | (rc[..., 1] < reach) | (rc[..., 0] >= h - reach) | (rc[..., 1] >= w - reach)
    rc[far] = reach
    return rc, padded


def _pose(prior: Pose2, turn: float, di: int, dj: int, res: float) -> Pose2:
    return Pose2(prior.x + dj * res, prior.y + di * res, float(math.remainder(prior.yaw + turn, 2 * math.pi)))


def correlative_search_reference(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
) -> Match:
    """Every turn and every whole-cell shift in the windows, scored in full (the reference)."""
    res = field.spec.resolution_m
    k = int(math.floor(xy_window_m / res + 1e-9))
    turns = _turns(turn_window_rad, turn_step_rad)
    rc, padded = _lattice(field, points, prior, turns, k)
    shifts = np.arange(-k, k + 1)
    rows = rc[:, None, None, :, 0] + shifts[None, :, None, None]  # (T, S, 1, N)
    cols = rc[:, None, None, :, 1] + shifts[None, None, :, None]  # (T, 1, S, N)
    scores = padded[rows, cols].sum(axis=-1)  # (T, S, S)
    t, i, j = np.unravel_index(int(np.argmax(scores)), scores.shape)
    return Match(
        _pose(prior, float(turns[t]), int(shifts[i]), int(shifts[j]), res),
        float(scores[t, i, j]) / (FIELD_UNITS * len(points)),
    )


def correlative_search(
    field: LikelihoodField,
    points: np.ndarray,
    prior: Pose2,
    *,
    xy_window_m: float,
    turn_window_rad: float,
    turn_step_rad: float,
    block_cells: int | None = None,
) -> Match:
    """The best turn and whole-cell shift in the windows, by branch and bound (same result as the reference).

    Shifts are grouped in ``block_cells`` x ``block_cells`` blocks (by default a
    quarter of the window's side, at least 4: measured fastest on office scans). A block's
    bound scores the points on a field whose cells hold the maximum over the
    block's shifts, so it is never below any shift in it. Blocks are opened
    best bound first, a batch at a time, until no unopened bound can beat
    the best score found; ties go to the reference's order (turn, row, column).
    """
    res = field.spec.resolution_m
    k = int(math.floor(xy_window_m / res + 1e-9))
    f = max(1, int(block_cells)) if block_cells is not None else max(4, (2 * k + 1) // 4)
    turns = _turns(turn_window_rad, turn_step_rad)
    rc, padded = _lattice(field, points, prior, turns, k + f)
    n_side = 2 * k + 1
    n_blocks = -(-n_side // f)
    # upper[r, c] = max of padded[r : r + f, c : c + f] (a forward window; cv2.dilate centres its kernel).
    upper = cv2.dilate(
        padded.astype(np.float32),
        np.ones((f, f), np.uint8),
        anchor=(0, 0),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    ).astype(np.int32)  # exact: whole numbers below 2**24
    starts = -k + f * np.arange(n_blocks)  # first shift of each block
    rows = rc[:, None, None, :, 0] + starts[None, :, None, None]
    cols = rc[:, None, None, :, 1] + starts[None, None, :, None]
    bounds = upper[rows, cols].sum(axis=-1).ravel()  # (T * B * B,)
    order = np.argsort(-bounds, kind="stable")
    best_score, best_key = -np.inf, None
    offsets = np.arange(f)
    batch = max(4, len(order) // 64)
    for lo in range(0, len(order), batch):
        chosen = order[lo : lo + batch]
        if bounds[chosen[0]] < best_score:
            break
        t, bi, bj = np.unravel_index(chosen, (len(turns), n_blocks, n_blocks))
        di = starts[bi][:, None] + offsets[None, :]  # (C, f)
        dj = starts[bj][:, None] + offsets[None, :]
        valid = (di[:, :, None] <= k) & (dj[:, None, :] <= k)  # (C, f, f)
        r = rc[t][:, None, None, :, 0] + di[:, :, None, None]  # (C, f, 1, N)
        c = rc[t][:, None, None, :, 1] + dj[:, None, :, None]  # (C, 1, f, N)
        s = np.where(valid, padded[r, c].sum(axis=-1), -np.inf)  # (C, f, f)
        # The reference's order: flat index over (turn, row shift, column shift).
        key = (t[:, None, None] * n_side + (di[:, :, None] + k)) * n_side + (dj[:, None, :] + k)
        top = s.max()
        if top > best_score or (top == best_score and best_key is not None):
            tied = s == top
            cand = int(key[tied].min())
            if top > best_score or cand < best_key:
                best_score, best_key = float(top), cand
    t, i, j = np.unravel_index(best_key, (len(turns), n_side, n_side))
    return Match(
        _pose(prior, float(turns[t]), int(i) - k, int(j) - k, res), best_score / (FIELD_UNITS * len(points))
    )


def refine(field: LikelihoodField, points: np.ndarray, start: Pose2, *, iterations: int) -> Match:
    """Gauss-Newton on ``sum (1 - F(p))²`` over (x, y, θ), from ``start``; keeps the best score seen."""

    def score_at(pose: Pose2) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        xy = np.stack(
            [pose.x + c * points[:, 0] - s * points[:, 1], pose.y + s * points[:, 0] + c * points[:, 1]], -1
        )
        val, grad = field.sample(xy)
        d_theta = np.stack([-s * points[:, 0] - c * points[:, 1], c * points[:, 0] - s * points[:, 1]], -1)
        return math.fsum(val) / len(val), val, grad, d_theta  # fsum: exact, so the same on every machine

    best = start
    best_score, val, grad, d_theta = score_at(start)
    pose = start
    for _ in range(iterations):
        jac = np.column_stack([grad[:, 0], grad[:, 1], (grad * d_theta).sum(axis=1)])  # d F / d (x, y, θ)
        hess = jac.T @ jac + 1e-6 * np.eye(3)
        step = np.linalg.solve(hess, jac.T @ (1.0 - val))
        if not np.all(np.isfinite(step)) or np.abs(step).max() < 1e-6:
            break
        pose = Pose2(
            pose.x + step[0], pose.y + step[1], float(math.remainder(pose.yaw + step[2], 2 * math.pi))
        )
        score, val, grad, d_theta = score_at(pose)
        if score <= best_score:
            break
        best, best_score = pose, score
    return Match(best, best_score)
