"""What a map looks like, in figures that need no truth: how much is wall, how thick, how speckled.

These are the figures the realism table (``gridmerge eval realism``) compares
between simulated and real maps. Each is a plain function of one occupancy
grid's three classes; give every map at the same resolution (the table brings
them to 0.05 m, class-aware, as the quality scorer does), since counts of cells
and morphological sizes are in cells.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from mapping.grid import OccupancyGrid

#: Occupied components of at most this many cells (8-connected) are specks: legs, posts, noise.
SPECK_MAX_CELLS = 3
#: The side (cells) of the square opening whose removed free cells are spikes.
SPIKE_OPENING_CELLS = 5
#: Removed free groups of at least this many cells (8-connected) are spikes, not ragged edges.
SPIKE_MIN_CELLS = 20
#: Free cells further than this from any occupied cell count as open space.
OPEN_DISTANCE_M = 3.0
AREA_UNIT_M2 = 100.0


@dataclass(frozen=True)
class Appearance:
    """The figures of one map. Densities are per :data:`AREA_UNIT_M2` of known area."""

    occupied_share: float
    wall_thickness_m: float
    specks_per_100m2: float
    spikes_per_100m2: float
    open_share: float

    def as_dict(self) -> dict:
        return asdict(self)


FIGURES = tuple(Appearance.__dataclass_fields__)


def appearance(grid: OccupancyGrid) -> Appearance:
    """The figures of ``grid``; NaN where a map has nothing to measure (no known or no occupied cell).

    - ``occupied_share``: occupied cells over known cells.
    - ``wall_thickness_m``: the median, over the occupied cells on the medial axis
      of the occupied set, of twice their distance to the nearest cell that is
      not occupied. The medial axis here is the ridge of that distance: cells not
      smaller than either neighbour, and larger than one, along a row, a column
      or a diagonal (a plateau along a wall is not a ridge across it).
    - ``specks_per_100m2``: 8-connected occupied components of at most
      :data:`SPECK_MAX_CELLS` cells.
    - ``spikes_per_100m2``: 8-connected groups of at least :data:`SPIKE_MIN_CELLS`
      free cells that a :data:`SPIKE_OPENING_CELLS`-square opening of the free set
      removes: thin rays of free space, as beams through glass or doorways leave.
    - ``open_share``: known cells that are free and further than
      :data:`OPEN_DISTANCE_M` from every occupied cell, over known cells.
    """
    occ, free = grid.occupied, grid.free
    res = grid.resolution_m
    known = int(occ.sum() + free.sum())
    if known == 0:
        return Appearance(*(float("nan"),) * len(FIGURES))
    per_area = AREA_UNIT_M2 / (known * res * res)
    return Appearance(
        occupied_share=float(occ.sum()) / known,
        wall_thickness_m=wall_thickness_m(occ, res),
        specks_per_100m2=speck_count(occ) * per_area,
        spikes_per_100m2=spike_count(free) * per_area,
        open_share=float((free & _far_from(occ, OPEN_DISTANCE_M / res)).sum()) / known,
    )


def wall_thickness_m(occupied: np.ndarray, resolution_m: float) -> float:
    """See :func:`appearance`; NaN without occupied cells."""
    if not occupied.any():
        return float("nan")
    # Distance (cells) from each occupied cell's centre to the nearest non-occupied one; the padding
    # makes the grid's border count as non-occupied.
    padded = np.pad(occupied, 1).astype(np.uint8)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    c = dist[1:-1, 1:-1]
    ridge = np.zeros_like(occupied)
    for (r0, c0), (r1, c1) in (((0, 1), (2, 1)), ((1, 0), (1, 2)), ((0, 0), (2, 2)), ((0, 2), (2, 0))):
        a = dist[r0 : r0 + c.shape[0], c0 : c0 + c.shape[1]]
        b = dist[r1 : r1 + c.shape[0], c1 : c1 + c.shape[1]]
        ridge |= (c >= a) & (c >= b) & ((c > a) | (c > b))
    ridge &= occupied
    return float(np.median(2.0 * c[ridge]) * resolution_m)


def speck_count(occupied: np.ndarray) -> int:
    """8-connected occupied components of at most :data:`SPECK_MAX_CELLS` cells."""
    n, _, stats, _ = cv2.connectedComponentsWithStats(occupied.astype(np.uint8), connectivity=8)
    return int(np.sum(stats[1:n, cv2.CC_STAT_AREA] <= SPECK_MAX_CELLS))


def spike_count(free: np.ndarray) -> int:
    """8-connected groups of at least :data:`SPIKE_MIN_CELLS` free cells that the opening removes."""
    f = free.astype(np.uint8)
    kernel = np.ones((SPIKE_OPENING_CELLS, SPIKE_OPENING_CELLS), np.uint8)
    opened = cv2.morphologyEx(f, cv2.MORPH_OPEN, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    removed = (f > opened).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(removed, connectivity=8)
    return int(np.sum(stats[1:n, cv2.CC_STAT_AREA] >= SPIKE_MIN_CELLS))


def _far_from(occupied: np.ndarray, distance_cells: float) -> np.ndarray:
    if not occupied.any():
        return np.ones(occupied.shape, bool)
    dist = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist > distance_cells
