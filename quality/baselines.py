"""No-reference baselines the CNN score is compared against (none of them needs the truth).

Three are from Filatov et al. (2017), "2D SLAM quality evaluation methods":
the proportion of occupied cells, the number of corners and the number of
enclosed areas, each of which grows as noise blurs, doubles and speckles
walls. The fourth is the map's entropy. Filatov compares maps of one
environment; the benchmark's maps differ in size, so corners and enclosed
areas are counted per 100 occupied cells (a map twice as large is not twice
as bad). Each returns one float per map; the evaluation compares them with
ψ through rank correlation, so only their ordering of maps matters.
"""

from __future__ import annotations

import cv2
import numpy as np

from mapping import OccupancyGrid


def occupied_proportion(grid: OccupancyGrid) -> float:
    """Occupied cells over known cells (0 for a map with no known cell).

    >>> occupied_proportion(OccupancyGrid.from_trinary(np.array([[100, 0, 0, -1]]), 0.05))
    0.3333333333333333
    """
    known = int(grid.known.sum())
    return float(grid.occupied.sum()) / known if known else 0.0


def corner_count(grid: OccupancyGrid, *, per_occupied: bool = True) -> float:
    """Corners of the occupied-cell image (Shi-Tomasi), per 100 occupied cells by default."""
    occ = grid.occupied.astype(np.float32)
    if occ.sum() == 0:
        return 0.0
    corners = cv2.goodFeaturesToTrack(occ, maxCorners=0, qualityLevel=0.05, minDistance=2, blockSize=3)
    n = 0 if corners is None else len(corners)
    return 100.0 * n / float(occ.sum()) if per_occupied else float(n)


def enclosed_areas(grid: OccupancyGrid, *, per_occupied: bool = True) -> float:
    """Regions of non-occupied cells walled in completely (not touching the map's border).

    A clean map has a few (rooms closed by their walls); speckle and doubled
    walls add many tiny ones. 4-connected regions, per 100 occupied cells by default.
    """
    occ = grid.occupied
    if not occ.any():
        return 0.0
    n, labels = cv2.connectedComponents((~occ).astype(np.uint8), connectivity=4)
    border = np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))
    inside = set(range(1, n)) - set(border.tolist())
    return 100.0 * len(inside) / float(occ.sum()) if per_occupied else float(len(inside))


def map_entropy(grid: OccupancyGrid) -> float:
    """Mean binary entropy (bits) of the observed cells (log-odds not 0); 0 for an empty map.

    >>> round(map_entropy(OccupancyGrid.from_prob(np.array([[0.5, 0.9, 0.1]]), 0.05)), 4)
    0.469
    """
    observed = grid.logodds != 0
    if not observed.any():
        return 0.0
    p = np.clip(grid.prob[observed].astype(np.float64), 1e-12, 1 - 1e-12)
    return float(np.mean(-(p * np.log2(p) + (1 - p) * np.log2(1 - p))))


#: The baselines by name, as the evaluation report lists them.
BASELINES = {
    "occupied_proportion": occupied_proportion,
    "corner_count": corner_count,
    "enclosed_areas": enclosed_areas,
    "map_entropy": map_entropy,
}
