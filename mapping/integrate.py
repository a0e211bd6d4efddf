"""Log-odds integration of a laser scan with an inverse sensor model.

Every beam is traced through the grid with Bresenham's line, vectorised over
all beams at once: cells along a beam are observed free, the cell of a hit is
observed occupied. A beam with no return (at or beyond ``range_max_m``, or
NaN/inf) only clears space, up to ``free_limit_m``. Within one scan a cell is
updated at most once, and occupied wins over free, so a scan's effect does not
depend on how many beams happen to cross a cell near the sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mapping.grid import LOGODDS_LIMIT, GridSpec, OccupancyGrid, Pose2


@dataclass(frozen=True)
class InverseSensorModel:
    """Log-odds increments per observation, and the clamp (Probabilistic Robotics, 9.2)."""

    logodds_occ: float = 0.85
    logodds_free: float = -0.4
    logodds_min: float = -LOGODDS_LIMIT
    logodds_max: float = LOGODDS_LIMIT

    def __post_init__(self) -> None:
        if not (self.logodds_occ > 0 > self.logodds_free):
            raise ValueError(
                f"need logodds_occ > 0 > logodds_free, got {self.logodds_occ=}, {self.logodds_free=}"
            )
        if not (self.logodds_min < 0 < self.logodds_max):
            raise ValueError(
                f"need logodds_min < 0 < logodds_max, got {self.logodds_min=}, {self.logodds_max=}"
            )


def beam_endpoints(
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    sensor_pose: Pose2,
    range_min_m: float,
    range_max_m: float,
    free_limit_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """World endpoints ``(B, 2)`` of the usable beams and whether each one hit.

    Beams shorter than ``range_min_m`` are dropped; beams with no return end at
    ``min(range_max_m, free_limit_m)``.
    """
    r = np.asarray(ranges_m, dtype=np.float64)
    a = np.asarray(angles_rad, dtype=np.float64)
    if r.shape != a.shape or r.ndim != 1:
        raise ValueError(f"ranges and angles must be equal 1-D arrays, got {r.shape} and {a.shape}")
    if not 0 <= range_min_m < range_max_m:
        raise ValueError(f"need 0 <= range_min_m < range_max_m, got {range_min_m=}, {range_max_m=}")
    limit = range_max_m if free_limit_m is None else min(free_limit_m, range_max_m)
    finite = np.isfinite(r)
    hit = finite & (r < range_max_m)
    keep = ~finite | (r >= range_min_m)
    length = np.where(hit, r, limit)[keep]
    theta = a[keep] + sensor_pose.yaw
    xy = np.stack([sensor_pose.x + length * np.cos(theta), sensor_pose.y + length * np.sin(theta)], axis=-1)
    return xy, hit[keep]


def trace_cells(
    spec: GridSpec, origin_xy: tuple[float, float], ends_xy: np.ndarray, hit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices of the cells a scan observes free and occupied (unique, in-grid).

    Bresenham from the sensor's cell to each end cell, for all beams at once:
    along the major axis every step is a cell; the minor coordinate is
    ``round(t * d_minor / n)`` with halves rounded away from the start, which
    is exactly what the integer Bresenham of :func:`trace_cells_reference` does.
    """
    h, w = spec.shape
    start = np.floor(spec.world_to_cell(np.asarray(origin_xy, np.float64))).astype(np.int64)
    end = np.floor(spec.world_to_cell(ends_xy)).astype(np.int64).reshape(-1, 2)
    d = end - start  # (B, 2) as (drow, dcol)
    n = np.abs(d).max(axis=1)  # (B,) steps per beam
    if n.size == 0:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    t = np.arange(int(n.max()) + 1)[None, :]  # (1, T)
    n_safe = np.maximum(n, 1)[:, None]
    ad, sd = np.abs(d), np.sign(d)
    rows = start[0] + sd[:, :1] * ((2 * t * ad[:, :1] + n_safe) // (2 * n_safe))  # (B, T)
    cols = start[1] + sd[:, 1:] * ((2 * t * ad[:, 1:] + n_safe) // (2 * n_safe))  # (B, T)
    on_beam = t <= n[:, None]
    last = t == n[:, None]
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    flat = rows * w + cols
    occ_mask = last & hit[:, None] & inside
    free_mask = on_beam & ~(last & hit[:, None]) & inside
    occ = np.unique(flat[occ_mask])
    free = np.setdiff1d(np.unique(flat[free_mask]), occ, assume_unique=True)
    return free, occ


def trace_cells_reference(
    spec: GridSpec, origin_xy: tuple[float, float], ends_xy: np.ndarray, hit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray integer Bresenham: the slow, obvious reference for :func:`trace_cells`."""
    h, w = spec.shape
    r0, c0 = (int(v) for v in np.floor(spec.world_to_cell(np.asarray(origin_xy, np.float64))))
    free: set[int] = set()
    occ: set[int] = set()
    for (r1, c1), is_hit in zip(np.floor(spec.world_to_cell(ends_xy)).astype(int), hit, strict=True):
        cells = _bresenham(r0, c0, int(r1), int(c1))
        for k, (r, c) in enumerate(cells):
            if 0 <= r < h and 0 <= c < w:
                (occ if (is_hit and k == len(cells) - 1) else free).add(r * w + c)
    occ_arr = np.array(sorted(occ), np.int64)
    return np.array(sorted(free - occ), np.int64), occ_arr


def _bresenham(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int]]:
    """Integer Bresenham stepping the major axis, error term in half-cells."""
    dr, dc = abs(r1 - r0), abs(c1 - c0)
    sr, sc = (1 if r1 > r0 else -1), (1 if c1 > c0 else -1)
    n = max(dr, dc)
    cells = [(r0, c0)]
    if n == 0:
        return cells
    major_r = dr >= dc
    minor = dc if major_r else dr
    err = n  # 2 * fractional part offset by one half, in units of 1 / (2n)
    r, c, off = r0, c0, 0
    for _ in range(n):
        err += 2 * minor
        while err >= 2 * n:
            err -= 2 * n
            off += 1
        if major_r:
            r += sr
            c = c0 + sc * off
        else:
            c += sc
            r = r0 + sr * off
        cells.append((r, c))
    return cells


def integrate_scan_into(
    logodds: np.ndarray,
    spec: GridSpec,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    sensor_pose: Pose2,
    *,
    range_min_m: float,
    range_max_m: float,
    free_limit_m: float | None = None,
    model: InverseSensorModel = InverseSensorModel(),
) -> None:
    """Integrate one scan into a writable float32 log-odds array, in place (the hot path)."""
    if logodds.shape != spec.shape:
        raise ValueError(f"logodds shape {logodds.shape} does not match grid {spec.shape}")
    ends, hit = beam_endpoints(ranges_m, angles_rad, sensor_pose, range_min_m, range_max_m, free_limit_m)
    free, occ = trace_cells(spec, (sensor_pose.x, sensor_pose.y), ends, hit)
    flat = logodds.reshape(-1)
    flat[free] = np.maximum(flat[free] + model.logodds_free, model.logodds_min)
    flat[occ] = np.minimum(flat[occ] + model.logodds_occ, model.logodds_max)


def integrate_scan(
    grid: OccupancyGrid,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    sensor_pose: Pose2,
    *,
    range_min_m: float,
    range_max_m: float,
    free_limit_m: float | None = None,
    model: InverseSensorModel = InverseSensorModel(),
) -> OccupancyGrid:
    """A new grid with one scan integrated (``sensor_pose`` in the grid's frame).

    >>> g = OccupancyGrid.unknown(GridSpec((5, 5), 1.0))
    >>> g = integrate_scan(g, np.array([3.0]), np.array([0.0]), Pose2(0.5, 2.5, 0.0),
    ...                    range_min_m=0.1, range_max_m=4.0)
    >>> (g.logodds[2] > 0).astype(int).tolist(), (g.logodds[2] < 0).astype(int).tolist()
    ([0, 0, 0, 1, 0], [1, 1, 1, 0, 0])
    """
    lo = np.array(grid.logodds, dtype=np.float32, copy=True)
    integrate_scan_into(
        lo,
        grid.spec,
        ranges_m,
        angles_rad,
        sensor_pose,
        range_min_m=range_min_m,
        range_max_m=range_max_m,
        free_limit_m=free_limit_m,
        model=model,
    )
    return grid.with_logodds(lo)
