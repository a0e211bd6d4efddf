"""How the scan matcher degrades as scan noise grows: pose errors from known offsets, per range-noise level.

``python -m benchmarks.eval.matcher [--json] [--seeds 5]``. A 360-beam scan of office-v0
is cast with pymunk's reference ray cast from a start pose, and its map is the
reference. The same scan, with Gaussian range noise of each sigma added, is
matched from five priors up to 0.3 m and 10° off (the offsets of the SLAM issue's
test): the correlative search (±0.35 m, ±11° at 0.5°) and then the Gauss-Newton
refinement, as :class:`mapping.slam.Slam`'s front end does. Reported per sigma: the
median and the largest position (m) and heading (°) error over offsets and seeds.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from mapping import GridSpec, OccupancyGrid, Pose2, integrate_scan
from mapping.scan_match import LikelihoodField, correlative_search, refine
from sim import LaserConfig, build_space, cast_reference, make_world, sample_starts

#: Range-noise sigmas (m); the simulator's levels 0.25 to 1 add 0.01 to 0.06 m.
SIGMAS_M = (0.0, 0.01, 0.02, 0.04, 0.08)
#: The priors' offsets from the true pose: (x m, y m, yaw °).
OFFSETS = ((0.3, 0.0, 0.0), (0.0, -0.25, 0.0), (0.0, 0.0, 10.0), (-0.2, 0.2, -7.0), (0.3, -0.3, 10.0))


def measure(seeds: int = 5) -> list[dict]:
    world = make_world("office-v0", 0)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    start = sample_starts(world, 1, np.random.default_rng(3), robot_radius_m=0.15, resolution_m=0.05)[0]
    angles = laser.angles()
    ranges = cast_reference(build_space(world), start, angles, laser)
    spec = GridSpec((400, 400), 0.05, Pose2(start.x - 10.0, start.y - 10.0, 0.0))
    grid = integrate_scan(
        OccupancyGrid.unknown(spec), ranges, angles, start, range_min_m=0.1, range_max_m=laser.range_max_m
    )
    field = LikelihoodField.from_occupied(grid.occupied, spec, 0.08)
    hit = np.isfinite(ranges)
    rows = []
    for sigma in SIGMAS_M:
        pos, yaw = [], []
        for seed in range(seeds):
            rng = np.random.default_rng([seed, round(sigma * 1000)])
            noisy = ranges[hit] + rng.normal(0.0, sigma, int(hit.sum()))
            points = np.stack([noisy * np.cos(angles[hit]), noisy * np.sin(angles[hit])], -1)
            for dx, dy, dyaw in OFFSETS:
                prior = Pose2(start.x + dx, start.y + dy, start.yaw + math.radians(dyaw))
                coarse = correlative_search(
                    field, points, prior, xy_window_m=0.35, turn_window_rad=math.radians(11),
                    turn_step_rad=math.radians(0.5),
                )  # fmt: skip
                found = refine(field, points, coarse.pose, iterations=10).pose
                pos.append(math.hypot(found.x - start.x, found.y - start.y))
                yaw.append(abs(math.degrees(math.remainder(found.yaw - start.yaw, 2 * math.pi))))
        rows.append(
            {
                "range_sigma_m": sigma,
                "cases": len(pos),
                "position_m": {"median": float(np.median(pos)), "max": float(np.max(pos))},
                "heading_deg": {"median": float(np.median(yaw)), "max": float(np.max(yaw))},
            }
        )
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--seeds", type=int, default=5, help="noise draws per sigma and offset")
    args = p.parse_args()
    rows = measure(args.seeds)
    if args.json:
        sys.stdout.write(json.dumps({"evaluation": "matcher", "rows": rows}) + "\n")
        return
    print("| range noise σ (m) | cases | position error median / max (m) | heading error median / max (°) |")
    print("|---|---:|---|---|")
    for r in rows:
        pm, hd = r["position_m"], r["heading_deg"]
        print(
            f"| {r['range_sigma_m']:.2f} | {r['cases']} | {pm['median']:.4f} / {pm['max']:.4f} "
            f"| {hd['median']:.3f} / {hd['max']:.3f} |"
        )


if __name__ == "__main__":
    main()
