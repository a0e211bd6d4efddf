"""Speed of merging two 2000 x 2000 maps: weighted (quality scoring included) next to naive.

``python -m benchmarks.perf.merge --json``. The maps are a synthetic office
(rooms 4 m apart with doors, at 0.05 m) and a copy with 8 % of its known
cells flipped, on one grid, so no alignment is timed: only what the rule
costs. ``weighted`` scores both maps with the shipped quality model
(``quality.score``), then fuses; ``naive`` sums log-odds. The ratio is
weighted / naive, measured in the same run.
"""

from __future__ import annotations

import numpy as np

from benchmarks.perf.common import best_time_s, parser, report
from mapping import LOGODDS_LIMIT, OccupancyGrid
from merge import merge_maps

SIDE = 2000
RESOLUTION_M = 0.05


def office(side: int, rng: np.random.Generator) -> tuple[OccupancyGrid, OccupancyGrid]:
    """A clean synthetic office and a noisy copy of it."""
    lo = np.full((side, side), -LOGODDS_LIMIT, np.float32)
    room = 80
    walls = np.zeros((side, side), bool)
    walls[::room, :] = walls[:, ::room] = True
    idx = np.arange(side)
    doors = ((idx % room) > 30) & ((idx % room) < 46)
    walls[::room, :] &= ~doors[None, :]
    walls[:, ::room] &= ~doors[:, None]
    walls[:2, :] = walls[-2:, :] = walls[:, :2] = walls[:, -2:] = True
    lo[walls] = LOGODDS_LIMIT
    lo[:, : side // 10] = 0.0  # an unexplored strip
    clean = OccupancyGrid(lo, RESOLUTION_M)
    noisy_lo = lo.copy()
    flip = (rng.random(lo.shape) < 0.08) & (lo != 0)
    noisy_lo[flip] = -noisy_lo[flip]
    return clean, OccupancyGrid(noisy_lo, RESOLUTION_M)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    a, b = office(SIDE, np.random.default_rng(0))
    t_naive = best_time_s(lambda: merge_maps([a, b], "naive"), repeat=args.repeat)
    t_weighted = best_time_s(lambda: merge_maps([a, b], "weighted"), repeat=args.repeat)
    out = merge_maps([a, b], "weighted")
    report(
        {
            "benchmark": "merge",
            "maps": 2,
            "cells_per_map": SIDE * SIDE,
            "baseline": "naive merge (log-odds sum) of the same maps",
            "baseline_s": t_naive,
            "weighted_s": t_weighted,
            "ratio_weighted_to_naive": t_weighted / t_naive,
            "input_scores": out.input_scores,
            "shares": out.shares,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
