"""Simulation speed: the real-time factor per world and mapper for 2, 4 and 8 robots (360 beams at 10 Hz).

``python -m benchmarks.perf.sim --json [--world ID …] [--mapper ID …]``. Each
run simulates ``--duration`` seconds with noise level 0.5 and no coverage stop;
the real-time factor is simulated seconds over wall seconds (best of
``--repeat``). The worlds default to ``office-v0`` and ``office-v1`` (people and
glass) side by side; every world and mapper is timed in the same run.
``ratio`` is the 2-robot real-time factor of the last world and mapper,
``vs_odometry`` each mapper's factor over ``odometry-v0``'s in the same world.
"""

from __future__ import annotations

import time

from benchmarks.perf.common import parser, report
from sim import LaserConfig, SimConfig, run_simulation


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--robots", default="2,4,8", help="robot counts, comma-separated")
    p.add_argument(
        "--mapper", action="append", help="mapper ids (repeatable; default odometry-v0 graph-v1 graph-v2)"
    )
    p.add_argument("--world", action="append", help="world ids (repeatable; default office-v0 office-v1)")
    args = p.parse_args()
    laser = LaserConfig(beams=360, rate_hz=10.0)
    mappers = args.mapper or ["odometry-v0", "graph-v1", "graph-v2"]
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
