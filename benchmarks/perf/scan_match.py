"""Correlative scan matching against the brute force: every pose of the window scored one by one.

``python -m benchmarks.perf.scan_match --json``. A scan of the office world
(360 beams, cast with the raster laser from a start pose, thinned to 120 points as
the SLAM does) is searched for about a prior 0.25 m and 6° off, in the windows of
:class:`mapping.slam.SlamConfig`'s defaults (the front end's and the loop closure's), on the
likelihood field of the map made from that scan. Per window, three searches are timed, and all
must return the same pose as the brute force (:func:`mapping.scan_match.search_reference`):
the vectorised exhaustive search, branch and bound, and the one of those two that
:func:`mapping.scan_match.correlative_search` uses there. ``ratio`` is the brute force's time
over the used search's, in the window where it is lowest; ``bnb_ratio`` is the exhaustive
search's over branch and bound's, which shows where pruning pays.
"""

from __future__ import annotations

import math

import numpy as np

from benchmarks.perf.common import best_time_s, parser, report
from mapping import GridSpec, OccupancyGrid, Pose2, integrate_scan
from mapping.scan_match import (
    LikelihoodField,
    branch_and_bound_search,
    chosen_search,
    correlative_search,
    exhaustive_search,
    search_reference,
    window_poses,
)
from mapping.slam import SlamConfig
from sim import LaserConfig, RasterCaster, make_world, sample_starts


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    world = make_world("office-v0", 0)
    laser = LaserConfig(beams=360, range_max_m=8.0)
    spec = world.grid_spec(0.05)
    caster = RasterCaster(world.rasterize(spec, grow_cells=0.0), spec, laser)
    start = sample_starts(world, 1, np.random.default_rng(0), robot_radius_m=0.15, resolution_m=0.05)[0]
    angles = laser.angles()
    ranges = caster.cast_many([start], angles[None, :], None)[0]
    local = GridSpec((400, 400), 0.05, Pose2(start.x - 10.0, start.y - 10.0, 0.0))
    grid = integrate_scan(
        OccupancyGrid.unknown(local), ranges, angles, start, range_min_m=0.1, range_max_m=8.0
    )
    field = LikelihoodField.from_occupied(grid.occupied, local, 0.08)
    hit = np.flatnonzero(np.isfinite(ranges) & (ranges < 8.0))
    hit = hit[np.linspace(0, len(hit) - 1, 120).round().astype(int)]
    points = np.stack([ranges[hit] * np.cos(angles[hit]), ranges[hit] * np.sin(angles[hit])], -1)
    prior = Pose2(start.x + 0.2, start.y - 0.15, start.yaw + math.radians(6))
    c = SlamConfig()
    windows = {
        "front_end": dict(
            xy_window_m=c.search_xy_m, turn_window_rad=c.search_turn_rad, turn_step_rad=c.turn_step_rad
        ),
        "loop_closure": dict(
            xy_window_m=c.loop_search_xy_m,
            turn_window_rad=c.loop_search_turn_rad,
            turn_step_rad=c.loop_turn_step_rad,
        ),
    }
    rows = {}
    for name, w in windows.items():
        searches = {
            "exhaustive": exhaustive_search,
            "bnb": branch_and_bound_search,
            "used": correlative_search,
        }
        brute = search_reference(field, points, prior, **w)
        found = {key: search(field, points, prior, **w) for key, search in searches.items()}
        assert all(m == brute for m in found.values()), (name, brute, found)
        t_brute = best_time_s(lambda w=w: search_reference(field, points, prior, **w), repeat=1)
        t = {
            key: best_time_s(lambda s=s, w=w: s(field, points, prior, **w), repeat=args.repeat)
            for key, s in searches.items()
        }
        window = (w["xy_window_m"], w["turn_window_rad"], w["turn_step_rad"])
        rows[name] = {
            "poses": window_poses(spec.resolution_m, *window),
            "brute_force_s": t_brute,
            "exhaustive_s": t["exhaustive"],
            "bnb_s": t["bnb"],
            "used": chosen_search(spec.resolution_m, len(points), *window).__name__,
            "used_s": t["used"],
            "ratio": t_brute / t["used"],
            "bnb_ratio": t["exhaustive"] / t["bnb"],
            "same_pose": True,
        }
    report(
        {
            "benchmark": "scan_match",
            "points": len(points),
            "baseline": "search_reference (every pose scored one by one, timed once); "
            "fast: the search correlative_search uses in the window",
            "windows": rows,
            "ratio": min(r["ratio"] for r in rows.values()),
            "target_ratio": 10,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
