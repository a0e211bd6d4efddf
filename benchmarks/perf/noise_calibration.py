"""Noise calibration: mean ψ against the truth at each noise level, on office-v0.

``python -m benchmarks.perf.noise_calibration [--json] [--seeds 6]``. One
robot per run, 60 simulated seconds, frontier exploration; for every level
and seed, ψ (cells) between the truth and the robot's world-aligned map over
the area that map knows: ``picture_distance(truth, map_world, mask=map_world.known)``.
The table in ``docs/sim.md`` is this command's ``--markdown`` output.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from quality.metrics import picture_distance
from sim import SimConfig, run_simulation

LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)


def calibrate(seeds: int = 6, duration_s: float = 60.0, world: str = "office-v0") -> dict:
    rows = []
    for lv in LEVELS:
        psis = []
        for seed in range(seeds):
            res = run_simulation(
                SimConfig(
                    world=world,
                    world_seed=seed,
                    robots=1,
                    noise_levels=lv,
                    seed=seed,
                    duration_s=duration_s,
                    stop_coverage=None,
                )
            )
            mw = res.robots[0].map_world
            psis.append(picture_distance(res.truth, mw, mask=mw.known).psi_cells)
        rows.append(
            {
                "level": lv,
                "psi_mean": float(np.mean(psis)),
                "psi_std": float(np.std(psis)),
                "psi": [round(v, 4) for v in psis],
            }
        )
    means = [r["psi_mean"] for r in rows]
    return {
        "benchmark": "noise_calibration",
        "world": world,
        "seeds": seeds,
        "duration_s": duration_s,
        "metric": "psi_cells(truth, map_world, mask=map_world.known)",
        "levels": rows,
        "monotone": bool(all(b > a for a, b in zip(means, means[1:], strict=False))),
    }


def markdown(result: dict) -> str:
    lines = ["| level | mean ψ (cells) | std | per seed |", "|---|---|---|---|"]
    for r in result["levels"]:
        lines.append(
            f"| {r['level']:.2f} | {r['psi_mean']:.2f} | {r['psi_std']:.2f} | "
            + ", ".join(f"{v:.2f}" for v in r["psi"])
            + " |"
        )
    return "\n".join(lines)


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--markdown", action="store_true", help="print the docs table")
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--duration", type=float, default=60.0)
    args = p.parse_args()
    result = calibrate(args.seeds, args.duration)
    if args.json:
        sys.stdout.write(json.dumps(result) + "\n")
    elif args.markdown:
        print(markdown(result))
    else:
        print(markdown(result))
        print(f"monotone: {result['monotone']}")


if __name__ == "__main__":
    main()
