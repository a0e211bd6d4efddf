"""Laser ray casting: the raster cast against the pymunk reference, in one run.

``python -m benchmarks.perf.raycast --json``. Both cast the same scans (360
beams, 8 m) from 20 start poses in ``office-v0``; the fast ranges are checked
against the reference (median error and the share within 2 cells) before
anything is timed. ``ratio`` is one scan per call; ``batched`` gives the ratio
when the scans go through ``cast_many`` 2 and 8 at a time, as the simulator
casts its robots' scans.
"""

from __future__ import annotations

import numpy as np

from benchmarks.perf.common import best_time_s, parser, report
from sim import LaserConfig, RasterCaster, build_space, cast_reference, make_world, sample_starts
from sim.run import CAST_RESOLUTION_M

#: Scans per ``cast_many`` call, besides one per ``cast`` call (the headline ratio).
BATCHES = (2, 8)


def range_errors_cells(fast: np.ndarray, ref: np.ndarray, resolution_m: float) -> np.ndarray:
    """|fast - ref| in cells per beam; a beam that returns in one and not the other counts as 1e9."""
    ff, fr = np.isfinite(fast), np.isfinite(ref)
    diff = np.abs(np.where(ff, fast, 0.0) - np.where(fr, ref, 0.0)) / resolution_m
    return np.where(ff & fr, diff, np.where(ff == fr, 0.0, 1e9))


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    world = make_world("office-v0", 0)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    spec = world.grid_spec(CAST_RESOLUTION_M)
    caster = RasterCaster(world.rasterize(spec, grow_cells=0.0), spec, laser)
    space = build_space(world)
    poses = sample_starts(world, 20, np.random.default_rng(0), robot_radius_m=0.15, min_separation_m=0.5)
    angles = laser.angles()
    errs = np.concatenate(
        [
            range_errors_cells(
                caster.cast(p, angles), cast_reference(space, p, angles, laser), spec.resolution_m
            )
            for p in poses
        ]
    )
    median, within2 = float(np.median(errs)), float((errs <= 2).mean())
    assert median <= 1 and within2 >= 0.97, f"fast cast disagrees: median {median}, within 2 cells {within2}"

    t_ref = best_time_s(lambda: [cast_reference(space, p, angles, laser) for p in poses], repeat=args.repeat)
    t_fast = best_time_s(lambda: [caster.cast(p, angles) for p in poses], repeat=args.repeat)
    # The simulator casts all its robots' scans in one call (cast_many): time groups of 2 and 8 too.
    batched = {}
    for size in BATCHES:
        calls = [
            (poses[i : i + size], np.broadcast_to(angles, (len(poses[i : i + size]), len(angles))))
            for i in range(0, len(poses), size)
        ]
        t = best_time_s(lambda calls=calls: [caster.cast_many(g, a) for g, a in calls], repeat=args.repeat)
        batched[str(size)] = {"fast_s_per_scan": t / len(poses), "ratio": t_ref / t}
    report(
        {
            "benchmark": "raycast",
            "scans": len(poses),
            "beams_per_scan": laser.beams,
            "baseline": "pymunk segment_query_first per beam (cast_reference)",
            "baseline_s_per_scan": t_ref / len(poses),
            "fast_s_per_scan": t_fast / len(poses),
            "ratio": t_ref / t_fast,
            "batched": batched,
            "target_ratio": 10,
            "median_error_cells": median,
            "within_2_cells": within2,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
