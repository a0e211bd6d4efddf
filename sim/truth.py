"""The true map of a world, and where robots may start in it.

Occupied is the geometry; free is the interior reachable from the robots'
starts (4-connected, so nothing leaks through a diagonal wall); the rest,
including the inside of walls and the world's exterior, is unknown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from mapping import LOGODDS_LIMIT, ConfigError, GridSpec, OccupancyGrid, Pose2
from mapping.regions import largest_region
from sim.worlds import World


def reachable_free(
    world: World,
    spec: GridSpec,
    starts_xy: Sequence[Sequence[float]] | None = None,
    occupied: np.ndarray | None = None,
) -> np.ndarray:
    """Boolean mask of the free cells reachable from ``starts_xy``.

    Without starts it is the world's interior: the region of its
    ``interior_xy``, else the largest free region that does not touch the grid's border.
    """
    occ = world.rasterize(spec) if occupied is None else occupied
    if (starts_xy is None or not len(starts_xy)) and world.interior_xy is not None:
        starts_xy = [world.interior_xy]
    if starts_xy is not None and len(starts_xy):
        _, lab = cv2.connectedComponents((~occ).astype(np.uint8), connectivity=4)
        rc = np.floor(spec.world_to_cell(np.asarray(starts_xy, np.float64).reshape(-1, 2))).astype(int)
        h, w = spec.shape
        ids = {int(lab[r, c]) for r, c in rc if 0 <= r < h and 0 <= c < w and lab[r, c] > 0}
        return np.isin(lab, list(ids)) if ids else np.zeros(spec.shape, bool)
    interior = largest_region(~occ, off_border=True)
    if not interior.any():
        raise ConfigError(f"world {world.id!r} has no enclosed free space")
    return interior


def ground_truth(
    world: World,
    resolution_m: float,
    *,
    starts_xy: Sequence[Sequence[float]] | None = None,
    margin_m: float = 0.5,
) -> OccupancyGrid:
    """The true map on :meth:`World.grid_spec` (saturated log-odds: occupied, free, unknown).

    >>> from sim.worlds import make_world
    >>> t = ground_truth(make_world("maze-v0", seed=0), 0.1)
    >>> bool(t.occupied.any() and t.free.any())
    True
    """
    spec = world.grid_spec(resolution_m, margin_m)
    occ = world.rasterize(spec)
    free = reachable_free(world, spec, starts_xy, occupied=occ)
    lo = np.zeros(spec.shape, np.float32)
    lo[free] = -LOGODDS_LIMIT
    lo[occ] = LOGODDS_LIMIT
    return OccupancyGrid(lo, spec.resolution_m, spec.origin)


def sample_starts(
    world: World,
    n: int,
    rng: np.random.Generator,
    *,
    robot_radius_m: float,
    min_separation_m: float = 1.5,
    resolution_m: float = 0.05,
) -> list[Pose2]:
    """``n`` start poses in the world's interior, clear of walls and ``min_separation_m`` apart.

    Raises :class:`mapping.ConfigError` when the free space cannot hold ``n`` robots.
    """
    if n < 1:
        raise ConfigError(f"robots must be >= 1, got {n}")
    spec = world.grid_spec(resolution_m)
    free = reachable_free(world, spec)
    clearance = cv2.distanceTransform(free.astype(np.uint8), cv2.DIST_L2, 5) * resolution_m
    ok = np.argwhere(clearance >= robot_radius_m + 0.25)
    if len(ok) == 0:
        raise ConfigError(f"world {world.id!r} has no room for a robot of radius {robot_radius_m} m")
    order = rng.permutation(len(ok))[:20000]  # plenty, and bounded when asked for too many
    chosen: list[np.ndarray] = []
    for k in order:
        xy = spec.cell_to_world(ok[k] + 0.5)
        if all(math.dist(xy, c) >= min_separation_m for c in chosen):
            chosen.append(xy)
            if len(chosen) == n:
                break
    if len(chosen) < n:
        raise ConfigError(
            f"world {world.id!r} can hold only {len(chosen)} robots {min_separation_m} m apart, asked for {n}"
        )
    yaws = rng.uniform(-math.pi, math.pi, n)
    return [Pose2(float(x), float(y), float(yaw)) for (x, y), yaw in zip(chosen, yaws, strict=True)]
