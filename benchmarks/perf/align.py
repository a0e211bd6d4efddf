"""Speed of estimating an alignment on a 1000 x 1000 pair: every estimator next to orb-v0.

``python -m benchmarks.perf.align --json``. The pair is the real willow_garage
map (0.1 m, from ``../shared/real_maps``) cut to its first 1000 columns, and
its last 1000 columns turned by 30° and shifted (3 m, -2 m), redrawn on a grid
of their own: 90 % shared. Without the real maps, the synthetic office of
:mod:`benchmarks.perf.merge` at 1000 x 1000 stands in (and the report says so).
The baseline is ``orb-v0``, the ``multirobot_map_merge`` method, timed in the
same run; each estimator's error against the true pose is reported too.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.bench.placement import alignment_errors
from benchmarks.eval.align import rigid_copy, window
from benchmarks.perf.common import best_time_s, parser, report
from benchmarks.perf.merge import office
from mapping import OccupancyGrid, Pose2
from merge.align import DEFAULT_ESTIMATOR, ESTIMATORS

TRUE_POSE = Pose2(3.0, -2.0, math.radians(30.0))
SIDE = 1000


def pair() -> tuple[str, OccupancyGrid, OccupancyGrid]:
    """The timed pair: what it is, map A, and map B (whose frame lies at TRUE_POSE in A's)."""
    from benchmarks.data.real_maps import load_real, real_map_paths

    paths = dict(real_map_paths())
    name = "willow_garage/willow_garage.yaml"
    if name in paths:
        grid = load_real(name, paths[name])
        label = f"{name}: columns 0-{SIDE} against columns {max(grid.shape) - SIDE}-{max(grid.shape)}, turned"
    else:
        grid = office(SIDE + SIDE // 10, np.random.default_rng(0))[0]
        label = f"synthetic office ({SIDE + SIDE // 10} cells a side; ../shared/real_maps absent)"
    span = SIDE / max(grid.shape)
    return label, window(grid, 0.0, span), rigid_copy(window(grid, 1.0 - span, 1.0), TRUE_POSE)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    label, a, b = pair()
    times, errors = {}, {}
    for name in ("orb-v0", *(e for e in ESTIMATORS if e != "orb-v0")):
        est = ESTIMATORS[name]
        est(a, b)  # warm: imports and first-call costs are not what is compared
        times[name] = best_time_s(lambda est=est: est(a, b), repeat=args.repeat)
        al = est(a, b)
        err_m, err_rad = alignment_errors(b, al.pose, TRUE_POSE)
        errors[name] = {"error_m": err_m, "error_deg": math.degrees(err_rad), "confidence": al.confidence}
    report(
        {
            "benchmark": "align",
            "pair": label,
            "shapes": [list(a.shape), list(b.shape)],
            "baseline": "orb-v0 (multirobot_map_merge's features + RANSAC) on the same pair",
            "baseline_s": times["orb-v0"],
            "times_s": times,
            "ratio_to_orb": {k: v / times["orb-v0"] for k, v in times.items()},
            "default": DEFAULT_ESTIMATOR,
            "ratio_default_to_orb": times[DEFAULT_ESTIMATOR] / times["orb-v0"],
            "errors": errors,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
