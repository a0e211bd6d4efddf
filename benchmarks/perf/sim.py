"""Simulation speed: the real-time factor per world and mapper for 2, 4 and 8 robots (360 beams at 10 Hz).

``python -m benchmarks.perf.sim --json [--world ID …] [--mapper ID …]``. Each
run simulates ``--duration`` seconds with noise level 0.5 and no coverage stop;
the real-time factor is simulated seconds over wall seconds (best of
``--repeat``). The worlds default to ``office-v0`` and ``office-v1`` (people and
glass) side by side; every world and mapper is timed in the same run.
``ratio`` is the 2-robot real-time factor of the last world and mapper,
``vs_odometry`` each mapper's factor over ``odometry-v0``'s in the same world.

``--scale`` times the scale case instead: 8 robots for 300 s in willow_garage
(about 100 x 100 m, from ``../shared/real_maps`` or ``$GRIDMERGE_REAL_MAPS``) at
level 0.2, seed 1000060, as ``gridmerge simulate --world …/willow_garage.yaml
--robots 8 --noise 0.2 --seed 1000060 --duration 300`` runs it, once per mapper
(default ``odometry-v0``, ``graph-v2`` and ``graph-v3``; use ``--repeat 1``: a run takes about a
minute).
``ratio`` is then the last mapper's real-time factor, against the target of 10.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
import warnings
from pathlib import Path

from benchmarks.perf.common import best_time_s, parser, report
from mapping import MapWarning
from sim import LaserConfig, SimConfig, run_simulation

REAL_MAPS = Path(  # ../shared/real_maps beside the repository, as the tests read it
    os.environ.get("GRIDMERGE_REAL_MAPS", Path(__file__).resolve().parents[2].parent / "shared" / "real_maps")
)
SCALE_WORLD = REAL_MAPS / "willow_garage" / "willow_garage.yaml"
#: The mappers timed unless ``--mapper`` says otherwise: the baseline, the last default and the default.
DEFAULT_MAPPERS = ("odometry-v0", "graph-v2", "graph-v3")


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--robots", default="2,4,8", help="robot counts, comma-separated")
    p.add_argument(
        "--mapper", action="append", help=f"mapper ids (repeatable; default {' '.join(DEFAULT_MAPPERS)})"
    )
    p.add_argument("--world", action="append", help="world ids (repeatable; default office-v0 office-v1)")
    p.add_argument("--scale", action="store_true", help="time the 8-robot willow_garage case instead")
    args = p.parse_args()
    if args.scale:
        _scale(args.mapper or list(DEFAULT_MAPPERS), args)
        return
    laser = LaserConfig(beams=360, rate_hz=10.0)
    mappers = args.mapper or list(DEFAULT_MAPPERS)
    worlds = args.world or ["office-v0", "office-v1"]
    table = {w: _world_rows(w, mappers, args, laser) for w in worlds}
    first = next(iter(table[worlds[-1]][mappers[-1]].values()))
    report(
        {
            "benchmark": "sim",
            "beams": laser.beams,
            "rate_hz": laser.rate_hz,
            "baseline": "real time",
            "worlds": table,
            "ratio": first["real_time_factor"],
            "target_ratio": 30,
        },
        as_json=args.json,
    )


def _scale(mappers: list[str], args: argparse.Namespace) -> None:
    """The scale case per mapper, best of ``--repeat``: the issue's own command, so its figure is this one."""
    if not SCALE_WORLD.is_file():
        print(f"{SCALE_WORLD}: not found (the scale case reads ../shared/real_maps)", file=sys.stderr)
        sys.exit(2)
    rows = {}
    for mapper in mappers:
        cfg = SimConfig(
            world=SCALE_WORLD, robot_count=8, noise_levels=0.2, seed=1000060, duration_s=300.0, mapper=mapper
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", MapWarning)  # the map's grey 205, read as unknown
            wall = best_time_s(lambda cfg=cfg: run_simulation(cfg), repeat=args.repeat)
        rows[mapper] = {"wall_s": wall, "real_time_factor": cfg.duration_s / wall}
    if "odometry-v0" in rows:
        for row in rows.values():
            row["vs_odometry"] = row["real_time_factor"] / rows["odometry-v0"]["real_time_factor"]
    report(
        {
            "benchmark": "sim-scale",
            "world": str(SCALE_WORLD),
            "robots": 8,
            "duration_s": 300.0,
            "baseline": "real time",
            "mappers": rows,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "ratio": rows[mappers[-1]]["real_time_factor"],
            "target_ratio": 10,
        },
        as_json=args.json,
    )


def _world_rows(world: str, mappers: list[str], args, laser: LaserConfig) -> dict[str, dict]:
    rows: dict[str, dict] = {m: {} for m in mappers}
    for mapper in mappers:
        for n in (int(v) for v in args.robots.split(",")):
            cfg = SimConfig(
                world=world,
                robot_count=n,
                noise_levels=0.5,
                seed=0,
                duration_s=args.duration,
                laser=laser,
                stop_coverage=None,
                mapper=mapper,
            )
            best = float("inf")
            for _ in range(max(1, args.repeat)):
                t0 = time.perf_counter()
                res = run_simulation(cfg)
                best = min(best, time.perf_counter() - t0)
            rows[mapper][str(n)] = {
                "wall_s": best,
                "sim_s": res.sim_time_s,
                "real_time_factor": res.sim_time_s / best,
            }
    if "odometry-v0" in rows:
        for by_n in rows.values():
            for n, row in by_n.items():
                row["vs_odometry"] = row["real_time_factor"] / rows["odometry-v0"][n]["real_time_factor"]
    return rows


if __name__ == "__main__":
    main()
