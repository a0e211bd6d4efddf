"""An example gridmerge plug-in: an estimator and a merge rule of one's own.

Use it by path or, once installed, by module or entry point::

    gridmerge align a.yaml b.yaml --estimator docs/examples/plugin.py:orb_or_sweep
    gridmerge merge a.yaml b.yaml --method docs/examples/plugin.py:FREE_WINS --out m.yaml

or register it in a package's ``pyproject.toml``::

    [project.entry-points."gridmerge.estimators"]
    orb-or-sweep = "my_package.plugin:orb_or_sweep"
    [project.entry-points."gridmerge.rules"]
    free-wins = "my_package.plugin:FREE_WINS"

The contracts are in docs/merge.md ("Bring your own method"); the tests run this file.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mapping import OccupancyGrid
from merge import Alignment, estimate
from merge.rules import Fusion, MergeRule


def orb_or_sweep(a: OccupancyGrid, b: OccupancyGrid) -> Alignment:
    """The ORB baseline when it is sure (it is fast), the rotation sweep when it is not."""
    fast = estimate(a, b, "orb-v0")
    chosen = fast if fast.confidence >= 0.9 else estimate(a, b, "sweep-v1")
    return dataclasses.replace(chosen, estimator=f"orb-or-sweep ({chosen.estimator})")


def fuse_free_wins(logodds: np.ndarray, known: np.ndarray) -> Fusion:
    """The most free evidence wins where maps disagree: the smallest log-odds of the maps that know a cell.

    ``logodds`` and ``known`` are ``(M, H, W)``, one layer per map on the shared grid;
    ``weights[m]`` says which map each cell came from.
    """
    key = np.where(known, logodds, np.inf)
    idx = key.argmin(axis=0)
    any_known = known.any(axis=0)
    fused = np.where(any_known, np.take_along_axis(logodds, idx[None], axis=0)[0], 0.0).astype(np.float32)
    weights = (np.arange(len(logodds))[:, None, None] == idx[None]) & any_known[None]
    return Fusion(fused, weights.astype(np.float32))


#: A rule that needs no quality (``quality=None``); ``"estimated"`` or ``"true"`` would get
#: ``fuse(logodds, known, quality, params)`` with the maps' region quality as well.
FREE_WINS = MergeRule("free-wins-v0", fuse_free_wins, None)
