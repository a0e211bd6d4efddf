"""The map-appearance figures of the realism table, on maps whose answers are known by construction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapping import LOGODDS_LIMIT, OccupancyGrid
from mapping.appearance import FIGURES, appearance, speck_count, spike_count, wall_thickness_m

RES = 0.05


def _grid(occ: np.ndarray, free: np.ndarray) -> OccupancyGrid:
    lo = np.zeros(occ.shape, np.float32)
    lo[free] = -LOGODDS_LIMIT
    lo[occ] = LOGODDS_LIMIT
    return OccupancyGrid(lo, RES)


def _room(side: int, wall: int) -> tuple[np.ndarray, np.ndarray]:
    """A square room of ``side`` cells with walls ``wall`` cells thick, free inside."""
    occ = np.zeros((side, side), bool)
    occ[:wall], occ[-wall:], occ[:, :wall], occ[:, -wall:] = True, True, True, True
    free = np.zeros_like(occ)
    free[wall:-wall, wall:-wall] = True
    return occ, free


@pytest.mark.parametrize(("wall", "expected_m"), [(1, 0.1), (2, 0.1), (3, 0.2), (5, 0.3)])
def test_wall_thickness_is_twice_the_ridge_distance(wall, expected_m):
    occ, _ = _room(120, wall)
    assert wall_thickness_m(occ, RES) == pytest.approx(expected_m)


def test_thicker_walls_measure_thicker():
    thin, thick = (wall_thickness_m(_room(120, w)[0], RES) for w in (1, 7))
    assert thick > thin


def test_specks_are_small_occupied_components():
    occ, free = _room(100, 1)
    for k in range(5):  # five single cells, a 3-cell bar, and a 4-cell block that is not a speck
        occ[20 + 10 * k, 20] = True
    occ[50, 50:53] = True
    occ[70:72, 70:72] = True
    free &= ~occ
    assert speck_count(occ) == 6


def test_spikes_are_thin_rays_of_free_space():
    occ, free = _room(100, 1)
    free = np.zeros((160, 100), bool)
    free[1:99, 1:99] = True
    free[99:150, 40:42] = True  # a ray two cells wide, 51 long: removed by the opening, a spike
    free[99:109, 60] = True  # one cell wide, 10 long: below the size of a spike
    assert spike_count(free) == 1
    g = _grid(np.pad(occ, ((0, 60), (0, 0))) & ~free, free)
    known_m2 = (g.occupied.sum() + g.free.sum()) * RES * RES
    assert appearance(g).spikes_per_100m2 == pytest.approx(100.0 / known_m2)


def test_open_share_counts_free_far_from_walls():
    occ, free = _room(200, 1)  # 10 m x 10 m: the cells more than 3 m from every wall form a 4 m square
    a = appearance(_grid(occ, free))
    assert a.open_share == pytest.approx((4.0 * 4.0) / (10.0 * 10.0), rel=0.05)
    assert a.occupied_share == pytest.approx(occ.sum() / (occ.sum() + free.sum()))
    small = appearance(_grid(*_room(100, 1)))  # 5 m x 5 m: nowhere 3 m from a wall
    assert small.open_share == 0.0


def test_empty_map_has_no_figures():
    a = appearance(OccupancyGrid(np.zeros((10, 10), np.float32), RES))
    assert all(math.isnan(getattr(a, f)) for f in FIGURES)
