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
                    robot_count=1,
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


def picture(path: str, levels=(0.0, 0.5, 1.0), seed: int = 0, duration_s: float = 60.0) -> None:
    """The truth and one robot's world-aligned map at each level, side by side, as a PNG."""
    import cv2

    from mapping import atomic_write_bytes
    from mapping.io import grid_to_pixels

    panels, truth = [], None
    for lv in levels:
        res = run_simulation(
            SimConfig(
                world="office-v0",
                robot_count=1,
                noise_levels=lv,
                seed=seed,
                duration_s=duration_s,
                stop_coverage=None,
            )
        )
        truth = res.truth
        panels.append((f"level {lv:g}", grid_to_pixels(res.robots[0].map_world)))
    panels.insert(0, ("truth", grid_to_pixels(truth)))
    tiles = []
    for label, img in panels:
        tile = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
        tile = cv2.copyMakeBorder(tile, 28, 4, 4, 4, cv2.BORDER_CONSTANT, value=(255, 255, 255))
        cv2.putText(tile, label, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    ok, png = cv2.imencode(".png", np.concatenate(tiles, axis=1))
    assert ok
    atomic_write_bytes(path, png.tobytes())


def main() -> None:
    import argparse

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.add_argument("--markdown", action="store_true", help="print the docs table")
    p.add_argument("--seeds", type=int, default=6)
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--picture", metavar="PNG", help="only draw the truth and maps at levels 0, 0.5, 1")
    args = p.parse_args()
    if args.picture:
        picture(args.picture, duration_s=args.duration)
        return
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
