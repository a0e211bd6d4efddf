"""Scan integration: vectorised Bresenham against the per-ray reference, in one run.

``python -m benchmarks.perf.integrate --json``. Both trace the same scans
(360 beams, up to 8 m, at 0.05 m per cell) into the same grid; the reference's
cell sets are checked equal to the fast ones before anything is timed.
"""

from __future__ import annotations

import numpy as np

from benchmarks.perf.common import best_time_s, parser, report
from mapping import GridSpec, Pose2
from mapping.integrate import beam_endpoints, integrate_scan_into, trace_cells, trace_cells_reference


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    rng = np.random.default_rng(0)
    spec = GridSpec((400, 400), 0.05, Pose2(-10.0, -10.0, 0.0))
    n_scans, beams = 20, 360
    poses = [Pose2(*rng.uniform(-5, 5, 2), float(rng.uniform(-np.pi, np.pi))) for _ in range(n_scans)]
    angles = np.linspace(-np.pi, np.pi, beams, endpoint=False)
    ranges = [rng.uniform(0.2, 9.0, beams) for _ in range(n_scans)]
    cases = [(p, *beam_endpoints(r, angles, p, 0.1, 8.0)) for p, r in zip(poses, ranges, strict=True)]
    for p, ends, hit in cases:
        fast, ref = (
            trace_cells(spec, (p.x, p.y), ends, hit),
            trace_cells_reference(spec, (p.x, p.y), ends, hit),
        )
        assert all(np.array_equal(a, b) for a, b in zip(fast, ref, strict=True)), "fast != reference"

    def reference() -> None:
        lo = np.zeros(spec.shape, np.float32).reshape(-1)
        for p, ends, hit in cases:
            free, occ = trace_cells_reference(spec, (p.x, p.y), ends, hit)
            lo[free] -= 0.4
            lo[occ] += 0.85

    def fast() -> None:
        lo = np.zeros(spec.shape, np.float32)
        for p, r in zip(poses, ranges, strict=True):
            integrate_scan_into(lo, spec, r, angles, p, range_min_m=0.1, range_max_m=8.0)

    t_ref = best_time_s(reference, repeat=args.repeat)
    t_fast = best_time_s(fast, repeat=args.repeat)
    report(
        {
            "benchmark": "integrate",
            "scans": n_scans,
            "beams_per_scan": beams,
            "baseline": "per-ray Python Bresenham (trace_cells_reference)",
            "baseline_s_per_scan": t_ref / n_scans,
            "fast_s_per_scan": t_fast / n_scans,
            "ratio": t_ref / t_fast,
            "target_ratio": 50,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
