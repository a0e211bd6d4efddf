"""Simulation speed: the real-time factor for 2, 4 and 8 robots (360 beams at 10 Hz, office-v0).

``python -m benchmarks.perf.sim --json``. Each run simulates ``--duration``
seconds with noise level 0.5 and no coverage stop; the real-time factor is
simulated seconds over wall seconds (best of ``--repeat``). The baseline is
real time itself, so ``ratio`` is the 2-robot real-time factor.
"""

from __future__ import annotations

import time

from benchmarks.perf.common import parser, report
from sim import LaserConfig, SimConfig, run_simulation


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--robots", default="2,4,8", help="robot counts, comma-separated")
    args = p.parse_args()
    laser = LaserConfig(beams=360, rate_hz=10.0)
    rows = {}
    for n in (int(v) for v in args.robots.split(",")):
        cfg = SimConfig(
            world="office-v0",
            robot_count=n,
            noise_levels=0.5,
            seed=0,
            duration_s=args.duration,
            laser=laser,
            stop_coverage=None,
        )
        best = float("inf")
        for _ in range(max(1, args.repeat)):
            t0 = time.perf_counter()
            res = run_simulation(cfg)
            best = min(best, time.perf_counter() - t0)
        rows[str(n)] = {"wall_s": best, "sim_s": res.sim_time_s, "real_time_factor": res.sim_time_s / best}
    first = next(iter(rows.values()))
    report(
        {
            "benchmark": "sim",
            "world": "office-v0",
            "beams": laser.beams,
            "rate_hz": laser.rate_hz,
            "baseline": "real time",
            "robots": rows,
            "ratio": first["real_time_factor"],
            "target_ratio": 50,
        },
        as_json=args.json,
    )


if __name__ == "__main__":
    main()
