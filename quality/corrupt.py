"""Corrupted copies of true maps, for tests and quick datasets: not a simulator, and not a noise model.

The simulator (``sim``) is the only source of map defects that the project
measures anything with: they come from lasers and odometry failing. This
module paints defects onto a true map directly, which is fast and needs no
simulation, so the tests of fragments, labels, datasets and training can have
maps of every quality in milliseconds (``gridmerge fragments --source
synthetic``). Nothing here is calibrated against real or simulated maps.
"""

from __future__ import annotations

import cv2
import numpy as np

from mapping import LOGODDS_LIMIT, OccupancyGrid

#: Side (cells) of the blocks that are drifted as a whole.
BLOCK_CELLS = 48


def corrupted(truth: OccupancyGrid, level: float, rng: np.random.Generator) -> OccupancyGrid:
    """A copy of ``truth`` whose defects grow with ``level`` in [0, 1].

    Observed area: the truth's known cells inside random blobs (frontiers).
    Defects: blocks of the map drifted by up to ``3 * level`` cells and laid
    over the rest (doubled walls), walls thickened, speckle in free space,
    holes in walls. At level 0 the observed part is the truth itself.
    """
    if not 0.0 <= level <= 1.0:
        raise ValueError(f"level must lie in [0, 1], got {level=}")
    h, w = truth.shape
    occ, free = truth.occupied.copy(), truth.free.copy()
    blobs = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), max(h, w) / 12)
    observed = blobs > np.quantile(blobs, rng.uniform(0.0, 0.4))
    for r in range(0, h, BLOCK_CELLS):
        for c in range(0, w, BLOCK_CELLS):
            if rng.random() < level:
                dr, dc = (int(v) for v in rng.integers(-3, 4, 2) * level)
                src = np.roll(truth.occupied, (dr, dc), axis=(0, 1))[r : r + BLOCK_CELLS, c : c + BLOCK_CELLS]
                occ[r : r + BLOCK_CELLS, c : c + BLOCK_CELLS] |= src
    if rng.random() < level:
        occ = cv2.dilate(occ.astype(np.uint8), np.ones((2, 2), np.uint8)).astype(bool)
    occ |= free & (rng.random((h, w)) < 0.03 * level**2)
    occ &= ~(rng.random((h, w)) < 0.15 * level)
    free &= ~occ
    lo = np.zeros((h, w), np.float32)
    strength = rng.uniform(1.5, LOGODDS_LIMIT, (h, w)).astype(np.float32)
    lo[free & observed] = -strength[free & observed]
    lo[occ & observed] = strength[occ & observed]
    return truth.with_logodds(lo)
