"""Connected regions of cell masks: the one place that picks "the largest region" of a map.

Worlds keep the largest open region of a cave, maps made into worlds put the
robots in their largest free region, and the true map's interior is the largest
free region off the border; all of them mean the same thing by it.
"""

from __future__ import annotations

import cv2
import numpy as np


def largest_region(mask: np.ndarray, *, connectivity: int = 4, off_border: bool = False) -> np.ndarray:
    """The largest connected region of ``mask`` (all False when there is none).

    Ties go to the region met first in row-major order. ``off_border`` considers
    only regions that touch no edge of the array (enclosed space).

    >>> m = np.array([[1, 0, 1, 1], [0, 0, 1, 0]], bool)
    >>> largest_region(m).astype(int).tolist()
    [[0, 0, 1, 1], [0, 0, 1, 0]]
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity=}")
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        np.asarray(mask).astype(np.uint8), connectivity=connectivity
    )
    area = stats[:, cv2.CC_STAT_AREA].astype(np.int64)
    area[0] = 0  # label 0 is the background (mask False)
    if off_border:
        area[np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))] = 0
    best = int(np.argmax(area))
    return labels == best if area[best] > 0 else np.zeros(labels.shape, bool)
