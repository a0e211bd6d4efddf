"""Log-odds integration of a laser scan with an inverse sensor model.

Every beam is traced through the grid with Bresenham's line, all beams at
once (OpenCV rasterises them in C): cells along a beam are observed free, the cell of a hit is
observed occupied. A beam with no return (at or beyond ``range_max_m``, or
NaN/inf) only clears space, up to ``free_limit_m``. Within one scan a cell is
updated at most once, and occupied wins over free, so a scan's effect does not
depend on how many beams happen to cross a cell near the sensor.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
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


@dataclass(frozen=True)
class ScanFootprint:
    """The cells one scan observes in a grid, within the window of the grid that the scan spans.

    ``free`` is a uint8 bitmap (1 = observed free) of the shape of
    ``grid[slices]``, and ``hits`` the ``(row, col)`` window coordinates of the
    occupied cells (possibly repeated), never also free. Kept apart from the
    update so that a scan inserted into several maps at one pose is traced once.
    """

    slices: tuple[slice, slice]
    free: np.ndarray
    hits: np.ndarray


def scan_window(
    spec: GridSpec, origin_xy: tuple[float, float], ends_xy: np.ndarray, hit: np.ndarray
) -> ScanFootprint | None:
    """The cells a scan observes (None when the scan misses the grid).

    All beams are rasterised in one ``cv2.polylines``
    call (8-connected Bresenham in C) on a bitmap holding every endpoint, so
    OpenCV never clips a line and each beam's cells are exactly those of
    :func:`trace_cells_reference`.
    """
    h, w = spec.shape
    start = np.floor(spec.world_to_cell(np.asarray(origin_xy, np.float64))).astype(np.int64)
    end = np.floor(spec.world_to_cell(ends_xy)).astype(np.int64).reshape(-1, 2)
    if end.shape[0] == 0:
        return None
    lo = np.minimum(start, end.min(axis=0))  # (row, col) of the bitmap's first cell
    hi = np.maximum(start, end.max(axis=0))
    win_h, win_w = (hi - lo + 1).tolist()
    # Beams in pairs, as 3-point polylines end -> sensor -> end: half the polylines
    # (OpenCV's per-polyline cost) for the same pixels, since OpenCV draws every line
    # left to right, whichever way it is given. An odd beam is paired with itself.
    ends_xy = (end - lo)[:, ::-1]  # (B, 2) as (x, y) bitmap pixels
    if len(ends_xy) % 2:
        ends_xy = np.vstack([ends_xy, ends_xy[-1:]])
    segments = np.empty((len(ends_xy) // 2, 3, 2), np.int32)  # (pair, point, xy)
    segments[:, 0] = ends_xy[0::2]
    segments[:, 1] = (start - lo)[::-1]
    segments[:, 2] = ends_xy[1::2]
    free = np.zeros((win_h, win_w), np.uint8)
    cv2.polylines(free, segments, isClosed=False, color=1, thickness=1, lineType=cv2.LINE_8)
    r0, c0 = max(lo[0], 0), max(lo[1], 0)
    r1, c1 = min(hi[0] + 1, h), min(hi[1] + 1, w)
    if r0 >= r1 or c0 >= c1:
        return None
    hits = end[hit] - (r0, c0)  # in the cropped window's coordinates
    hits = hits[(hits[:, 0] >= 0) & (hits[:, 0] < r1 - r0) & (hits[:, 1] >= 0) & (hits[:, 1] < c1 - c0)]
    free = free[r0 - lo[0] : r1 - lo[0], c0 - lo[1] : c1 - lo[1]]
    free[hits[:, 0], hits[:, 1]] = 0  # occupied wins within a scan
    return ScanFootprint(np.s_[r0:r1, c0:c1], free, hits)


def trace_cells(
    spec: GridSpec, origin_xy: tuple[float, float], ends_xy: np.ndarray, hit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Sorted flat indices of the cells a scan observes free and occupied (see :func:`scan_window`)."""
    window = scan_window(spec, origin_xy, ends_xy, hit)
    if window is None:
        return np.empty(0, np.int64), np.empty(0, np.int64)
    hits = window.hits
    flat = np.arange(spec.shape[0] * spec.shape[1]).reshape(spec.shape)[window.slices]
    return flat[window.free.view(bool)], np.unique(flat[hits[:, 0], hits[:, 1]])


def trace_cells_reference(
    spec: GridSpec, origin_xy: tuple[float, float], ends_xy: np.ndarray, hit: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-ray integer Bresenham: the slow, obvious reference for :func:`trace_cells`."""
    h, w = spec.shape
    r0, c0 = (int(v) for v in np.floor(spec.world_to_cell(np.asarray(origin_xy, np.float64))))
    free: set[int] = set()
    occ: set[int] = set()
    ends = np.floor(spec.world_to_cell(ends_xy)).astype(int).reshape(-1, 2)
    for (r1, c1), is_hit in zip(ends, hit, strict=True):
        for r, c in _bresenham(r0, c0, int(r1), int(c1)):
            if 0 <= r < h and 0 <= c < w:
                free.add(r * w + c)
        if is_hit and 0 <= r1 < h and 0 <= c1 < w:
            occ.add(int(r1) * w + int(c1))
    return np.array(sorted(free - occ), np.int64), np.array(sorted(occ), np.int64)


def _bresenham(r0: int, c0: int, r1: int, c1: int) -> list[tuple[int, int]]:
    """8-connected Bresenham with OpenCV's conventions (drawn left to right, step on err < 0)."""
    x0, y0, x1, y1 = c0, r0, c1, r1
    if x1 < x0:
        x0, y0, x1, y1 = x1, y1, x0, y0
    dx, dy = x1 - x0, abs(y1 - y0)
    sy = -1 if y1 < y0 else 1
    y_major = dy > dx
    major, minor = (dy, dx) if y_major else (dx, dy)
    err = major - 2 * minor
    x, y = x0, y0
    cells = []
    for _ in range(major + 1):
        cells.append((y, x))
        step_minor = err < 0
        err += -2 * minor + (2 * major if step_minor else 0)
        if y_major:
            y += sy
            x += int(step_minor)
        else:
            x += 1
            y += sy * int(step_minor)
    return cells


def scan_footprint(
    spec: GridSpec,
    ranges_m: np.ndarray,
    angles_rad: np.ndarray,
    sensor_pose: Pose2,
    *,
    range_min_m: float,
    range_max_m: float,
    free_limit_m: float | None = None,
) -> ScanFootprint | None:
    """The cells a scan from ``sensor_pose`` observes in a grid of ``spec`` (None when it misses)."""
    ends, hit = beam_endpoints(ranges_m, angles_rad, sensor_pose, range_min_m, range_max_m, free_limit_m)
    return scan_window(spec, (sensor_pose.x, sensor_pose.y), ends, hit)


def add_footprint(
    logodds: np.ndarray, footprint: ScanFootprint | None, model: InverseSensorModel = InverseSensorModel()
) -> None:
    """Apply one scan's observations to a writable float32 log-odds array, in place."""
    if footprint is None:
        return
    view = logodds[footprint.slices]  # cv2 updates this view of ``logodds`` in place
    cv2.add(view, model.logodds_free, dst=view, mask=footprint.free)
    cv2.max(view, model.logodds_min, dst=view)  # a no-op for cells already within bounds
    rr, cc = footprint.hits[:, 0], footprint.hits[:, 1]
    # Repeated hits assign the same value, computed from the pre-scan cells: one update each.
    view[rr, cc] = np.minimum(view[rr, cc] + np.float32(model.logodds_occ), np.float32(model.logodds_max))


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
    if logodds.shape != spec.shape or logodds.dtype != np.float32:
        raise ValueError(
            f"need float32 logodds of the grid's shape {spec.shape}, got {logodds.dtype} {logodds.shape}"
        )
    footprint = scan_footprint(
        spec,
        ranges_m,
        angles_rad,
        sensor_pose,
        range_min_m=range_min_m,
        range_max_m=range_max_m,
        free_limit_m=free_limit_m,
    )
    add_footprint(logodds, footprint, model)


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
