"""Fragments: the seed's 32 x 32 windows, their rate filters, positions, and region averaging.

A fragment qualifies when at least 0.4 of its cells are known and at least
0.025 are occupied (the seed's defaults). The rates of *every* window come
from one integral image (:func:`box_sums`), so filtering costs O(H W) whatever
the number of windows. Training takes qualifying windows at random places,
evaluation on the stride-8 lattice (the seed's step, and QualityNet's total
stride). :func:`region_mean` turns per-fragment values back into a per-cell
map (the mean over the fragments covering each cell), again with integral
images. All of it works at :data:`MODEL_RESOLUTION_M`; :func:`to_model_resolution`
and :func:`region_on_grid` move maps and region maps between that resolution
and a map's own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from mapping import GridSpec, MapValueError, OccupancyGrid, resample

#: Side of a fragment in cells (the seed's 32).
FRAGMENT_CELLS = 32
#: Minimum share of known cells in a qualifying fragment (the seed's 0.4).
MIN_KNOWN_RATE = 0.4
#: Minimum share of occupied cells in a qualifying fragment (the seed's 0.025).
MIN_OCCUPIED_RATE = 0.025
#: Lattice step for evaluation fragments (the seed's 8; QualityNet's total stride).
EVAL_STEP = 8
#: Input cells (per axis) one output of QualityNet depends on (valid padding; see quality.net).
RECEPTIVE_CELLS = 26
#: Where the network's view starts inside a fragment: the 26 x 26 view is centred.
VIEW_OFFSET = (FRAGMENT_CELLS - RECEPTIVE_CELLS) // 2
#: Every map is judged at this resolution, so that a fragment always spans
#: 32 x 0.05 = 1.6 m of the world whatever the map's own resolution.
MODEL_RESOLUTION_M = 0.05
#: Lattice outputs per tile side in :func:`quality.net.dense_good_prob` (bounds its memory).
TILE_OUTPUTS = 96


@dataclass(frozen=True)
class FragmentFilter:
    """The seed's fragment parameters; the defaults are the seed's."""

    size: int = FRAGMENT_CELLS
    min_known_rate: float = MIN_KNOWN_RATE
    min_occupied_rate: float = MIN_OCCUPIED_RATE

    def __post_init__(self) -> None:
        if self.size < 1:
            raise MapValueError(f"fragment size must be >= 1, got size={self.size!r}")
        for name in ("min_known_rate", "min_occupied_rate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise MapValueError(f"{name} must lie in [0, 1], got {name}={v!r}")


def box_sums(values: np.ndarray, size: int, *, step: int = 1) -> np.ndarray:
    """Sum of ``values`` over every ``size x size`` window, indexed by the window's first cell.

    Returns a ``(H - size + 1, W - size + 1)`` array (empty when the map is
    smaller than a window), from one integral image: float64, or exact int32
    counts for a boolean mask (half the memory, for the rate filters of big maps).
    With ``step`` > 1, only the windows on the stride-``step`` lattice:
    ``box_sums(values, size)[::step, ::step]``, for ``step**2`` times fewer sums.

    >>> box_sums(np.ones((4, 5)), 2)
    array([[4., 4., 4., 4.],
           [4., 4., 4., 4.],
           [4., 4., 4., 4.]])
    """
    v = np.asarray(values)
    counts = v.dtype == np.bool_
    h, w = v.shape
    if h < size or w < size:
        shape = ((max(h - size, -1)) // step + 1, (max(w - size, -1)) // step + 1)
        return np.zeros(shape, np.int32 if counts else np.float64)
    if counts:
        s = cv2.integral(v.view(np.uint8), sdepth=cv2.CV_32S)  # (H+1, W+1), s[r, c] = sum of v[:r, :c]
    else:
        s = cv2.integral(v.astype(np.float64, copy=False), sdepth=cv2.CV_64F)
    r1, r0 = slice(size, None, step), slice(0, h - size + 1, step)  # window ends and starts
    c1, c0 = slice(size, None, step), slice(0, w - size + 1, step)
    return s[r1, c1] - s[r0, c1] - s[r1, c0] + s[r0, c0]


def qualifying_windows(grid: OccupancyGrid, filt: FragmentFilter = FragmentFilter()) -> np.ndarray:
    """Boolean ``(H - size + 1, W - size + 1)``: which windows pass the seed's rate filters.

    >>> g = OccupancyGrid.from_trinary(np.pad(np.full((32, 32), 100), 1, constant_values=-1), 0.05)
    >>> qualifying_windows(g).sum(), qualifying_windows(g).shape
    (np.int64(9), (3, 3))
    """
    return qualifying_masks(grid.known, grid.occupied, filt)


def qualifying_masks(
    known: np.ndarray, occupied: np.ndarray, filt: FragmentFilter = FragmentFilter(), *, step: int = 1
) -> np.ndarray:
    """:func:`qualifying_windows` from a map's boolean known and occupied masks.

    With ``step`` > 1, only the windows on the stride-``step`` lattice (what a
    dense pass needs): ``qualifying_masks(known, occupied)[::step, ::step]``.
    """
    area = float(filt.size * filt.size)
    # Counts against rate x area; a small tolerance keeps a window exactly at a threshold in.
    ok = box_sums(known, filt.size, step=step) >= (filt.min_known_rate - 1e-9) * area
    return ok & (box_sums(occupied, filt.size, step=step) >= (filt.min_occupied_rate - 1e-9) * area)


def lattice_positions(qualifying: np.ndarray, step: int = EVAL_STEP) -> np.ndarray:
    """``(N, 2)`` int (row, col) first cells of the qualifying windows on the ``step`` lattice."""
    rows, cols = np.nonzero(qualifying[::step, ::step])
    return np.stack([rows * step, cols * step], axis=1).astype(np.int64)


def random_positions(qualifying: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """Up to ``n`` distinct qualifying windows drawn uniformly at random, in a reproducible order."""
    flat = np.flatnonzero(qualifying)
    pick = rng.choice(flat.size, size=min(n, flat.size), replace=False)
    rows, cols = np.unravel_index(flat[np.sort(pick)], qualifying.shape)
    return np.stack([rows, cols], axis=1).astype(np.int64)


def extract(array: np.ndarray, positions: np.ndarray, size: int = FRAGMENT_CELLS) -> np.ndarray:
    """The ``(N, size, size)`` windows of ``array`` whose first cells are ``positions``."""
    pos = np.asarray(positions, np.int64).reshape(-1, 2)
    if len(pos) == 0:
        return np.zeros((0, size, size), np.asarray(array).dtype)
    windows = np.lib.stride_tricks.sliding_window_view(array, (size, size))  # (H-s+1, W-s+1, s, s)
    return np.ascontiguousarray(windows[pos[:, 0], pos[:, 1]])


def region_sums(
    values: np.ndarray,
    positions: np.ndarray,
    shape: tuple[int, int],
    size: int = FRAGMENT_CELLS,
    step: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Sum of ``values`` over the fragments covering each cell (or ``step x step`` block), and their count.

    ``values[i]`` belongs to the fragment whose first cell is ``positions[i]``.
    A cell (r, c) is covered by the fragments starting in
    ``[r - size + 1, r] x [c - size + 1, c]``, so both are box sums over a
    grid of fragment starts. When the starts lie on a stride-``step`` lattice
    and ``size`` is a multiple of ``step``, every cell of a block is covered
    by the same fragments, so the sums are kept per block (``shape`` in
    blocks), ``step**2`` times smaller. Returns two float64 ``shape`` arrays.
    """
    pos = np.asarray(positions, np.int64).reshape(-1, 2)
    if size % step or (pos % step).any():
        raise ValueError(f"fragments of {size} cells on a stride-{step} lattice are needed for block sums")
    k = size // step
    h, w = shape
    starts_sum = np.zeros((h + k - 1, w + k - 1))
    starts_cnt = np.zeros_like(starts_sum)
    # Padding by k-1 on the top/left makes box window (a, b) cover starts a-k+1..a.
    at = (pos[:, 0] // step + k - 1, pos[:, 1] // step + k - 1)
    np.add.at(starts_sum, at, np.asarray(values, np.float64))
    np.add.at(starts_cnt, at, 1.0)
    return box_sums(starts_sum, k), box_sums(starts_cnt, k)


def mean_or_nan(total: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``total / count`` as float32, NaN where ``count`` is 0."""
    out = np.full(total.shape, np.nan, np.float32)
    covered = count > 0.5
    out[covered] = (total[covered] / count[covered]).astype(np.float32)
    return out


def region_mean(
    values: np.ndarray, positions: np.ndarray, shape: tuple[int, int], size: int = FRAGMENT_CELLS
) -> np.ndarray:
    """Per cell, the mean of ``values`` over the fragments that cover it; NaN where none does.

    >>> region_mean(np.array([1.0, 0.0]), np.array([[0, 0], [0, 1]]), (1, 3), size=1)
    array([[ 1.,  0., nan]], dtype=float32)
    """
    return mean_or_nan(*region_sums(values, positions, shape, size))


def to_model_resolution(grid: OccupancyGrid, resolution_m: float = MODEL_RESOLUTION_M) -> OccupancyGrid:
    """``grid`` at the model's resolution (same origin), or ``grid`` itself when it already is.

    A finer map is coarsened class-aware (a coarse cell is occupied if any of
    its parts is), so one-cell walls survive; a coarser one is upsampled by
    nearest cell. The training data sees both (its maps are simulated at
    0.025-0.1 m and pass through this same function).
    """
    if math.isclose(grid.resolution_m, resolution_m, rel_tol=1e-6):
        return grid
    return resample(grid, resolution_m)


def region_on_grid(region: np.ndarray, region_spec: GridSpec, spec: GridSpec) -> np.ndarray:
    """Look up a region map computed on ``region_spec`` at the cell centres of ``spec``.

    Both grids share their origin (see :func:`to_model_resolution`), so rows
    and columns map independently: one conversion of a column of row centres
    and a row of column centres, through ``mapping``'s world<->cell functions.
    Cells outside the region grid are NaN.
    """
    if region.shape == spec.shape and math.isclose(region_spec.resolution_m, spec.resolution_m):
        return region.astype(np.float32, copy=False)
    h, w = spec.shape
    row_xy = spec.cell_to_world(np.stack([np.arange(h) + 0.5, np.full(h, 0.5)], axis=1))
    col_xy = spec.cell_to_world(np.stack([np.full(w, 0.5), np.arange(w) + 0.5], axis=1))
    rows = np.floor(region_spec.world_to_cell(row_xy)[:, 0]).astype(np.int64)
    cols = np.floor(region_spec.world_to_cell(col_xy)[:, 1]).astype(np.int64)
    rh, rw = region.shape
    padded = np.pad(region.astype(np.float32), ((0, 1), (0, 1)), constant_values=np.nan)
    rows = np.where((rows >= 0) & (rows < rh), rows, rh)  # out of range -> the NaN pad row
    cols = np.where((cols >= 0) & (cols < rw), cols, rw)
    return padded[rows[:, None], cols[None, :]]
