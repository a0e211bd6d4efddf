"""ψ on a 2000x2000 map: the OpenCV L1 distance transform against scipy's chamfer transform.

``python -m benchmarks.perf.psi --json``. The two implementations must agree
to 1e-6 before they are timed.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_cdt

from benchmarks.perf.common import best_time_s, parser, report
from mapping import OccupancyGrid
from quality.metrics import picture_distance


def _rooms(rng: np.random.Generator, n: int) -> np.ndarray:
    """A trinary map of walled rectangles with speckle: a stand-in for a building."""
    data = np.full((n, n), -1, np.int8)
    for _ in range(60):
        r, c = rng.integers(0, n - 200, 2)
        h, w = rng.integers(50, 200, 2)
        data[r : r + h, c : c + w] = 0
        data[r, c : c + w] = data[r + h - 1, c : c + w] = 100
        data[r : r + h, c] = data[r : r + h, c + w - 1] = 100
    speckle = rng.random((n, n)) < 0.002
    data[speckle] = 100
    return data


def psi_scipy(t: OccupancyGrid, m: OccupancyGrid) -> float:
    """ψ with scipy's chamfer taxicab transform: the independent reference (also used by tests)."""
    total = 0.0
    for c in ("occupied", "free"):
        a, b = getattr(t, c), getattr(m, c)
        total += distance_transform_cdt(~b, metric="taxicab")[a].mean()
        total += distance_transform_cdt(~a, metric="taxicab")[b].mean()
    return float(total)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    rng = np.random.default_rng(0)
    n = 2000
    truth = OccupancyGrid.from_trinary(_rooms(rng, n), 0.05)
    test = truth.with_logodds(np.roll(truth.logodds, (4, -3), axis=(0, 1)))
    fast_value = picture_distance(truth, test).psi_cells
    assert abs(fast_value - psi_scipy(truth, test)) < 1e-6 * max(1.0, fast_value), "implementations disagree"
    t_ref = best_time_s(lambda: psi_scipy(truth, test), repeat=args.repeat)
    t_fast = best_time_s(lambda: picture_distance(truth, test), repeat=args.repeat)
    report(
        {
            "benchmark": "psi",
            "shape": [n, n],
            "psi_cells": fast_value,
            "baseline": "scipy.ndimage.distance_transform_cdt(taxicab)",
            "baseline_s": t_ref,
            "fast_s": t_fast,
            "ratio": t_ref / t_fast,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
