"""Noise calibration: what each noise level does to each mapper's maps, on office-v0.

``python -m benchmarks.perf.noise_calibration [--json] [--seeds 6] [--mapper ID …]``.
One robot per run, 60 simulated seconds, frontier exploration; for every
mapper, level and seed: ψ (cells) between the truth and the robot's
world-aligned map over the area that map knows
(``picture_distance(truth, map_world, mask=map_world.known)``), the final
heading error, the rigid-fit inlier share
(:func:`quality.metrics.rigid_fit_inlier_share`: ±1.5 m, ±10°, 2 cells) and
the loop closures accepted and wrong. The table in ``docs/sim.md`` is this
command's ``--markdown`` output; ``--inliers`` runs the SLAM issue's check
(2 robots, level 0.3, 90 s, seeds 0-9) and ``--picture PNG`` draws the levels.
"""

from __future__ import annotations

import json
import math
import sys

import numpy as np

from mapping import Pose2
from quality.metrics import picture_distance, rigid_fit_inlier_share
from sim import SimConfig, run_simulation
from sim.mappers import SLAM_MAPPER

LEVELS = (0.0, 0.25, 0.5, 0.75, 1.0)
MAPPERS = ("odometry-v0", "graph-v0", "graph-v1", "graph-v2", "graph-v3")


def robot_figures(res, robot) -> dict:
    """ψ over the known area, the final heading error, the rigid-fit inlier share and the loop closures."""
    mw = robot.map_world
    est = robot.map_to_world.compose(Pose2(*robot.trajectory.est[-1]))
    return {
        "psi": picture_distance(res.truth, mw, mask=mw.known).psi_cells,
        "heading_error_deg": abs(
            math.degrees(math.remainder(est.yaw - robot.trajectory.true[-1][2], 2 * math.pi))
        ),
        "inlier_share": rigid_fit_inlier_share(res.truth, robot.map, robot.map_to_world),
        "loop_closures": robot.mapping.get("loop_closures", 0),
        "wrong_loop_closures": robot.mapping.get("wrong_loop_closures", 0),
    }


def calibrate(
    seeds: int = 6, duration_s: float = 60.0, world: str = "office-v0", mappers: tuple[str, ...] = MAPPERS
) -> dict:
    rows = []
    for mapper in mappers:
        for lv in LEVELS:
            figs = []
            for seed in range(seeds):
                cfg = SimConfig(
                    world=world,
                    world_seed=seed,
                    robot_count=1,
                    noise_levels=lv,
                    seed=seed,
                    duration_s=duration_s,
                    stop_coverage=None,
                    mapper=mapper,
                )
                res = run_simulation(cfg)
                figs.append(robot_figures(res, res.robots[0]))
            psis = [f["psi"] for f in figs]
            rows.append(
                {
                    "mapper": mapper,
                    "level": lv,
                    "psi_mean": float(np.mean(psis)),
                    "psi_std": float(np.std(psis)),
                    "psi": [round(v, 4) for v in psis],
                    **{
                        k: float(np.mean([f[k] for f in figs]))
                        for k in ("heading_error_deg", "inlier_share", "loop_closures", "wrong_loop_closures")
                    },
                }
            )
    monotone = {
        m: bool(all(b > a for a, b in zip(means, means[1:], strict=False)))
        for m in mappers
        for means in [[r["psi_mean"] for r in rows if r["mapper"] == m]]
    }
    return {
        "benchmark": "noise_calibration",
        "world": world,
        "seeds": seeds,
        "duration_s": duration_s,
        "metric": "psi_cells(truth, map_world, mask=map_world.known)",
        "levels": rows,
        "monotone": monotone,
    }


def markdown(result: dict) -> str:
    lines = [
        "| mapper | level | mean ψ (cells) | std | final heading error (°) | rigid-fit inlier share "
        "| loop closures (wrong) | ψ per seed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in result["levels"]:
        lines.append(
            f"| {r['mapper']} | {r['level']:.2f} | {r['psi_mean']:.2f} | {r['psi_std']:.2f} "
            f"| {r['heading_error_deg']:.1f} | {r['inlier_share']:.3f} "
            f"| {r['loop_closures']:.1f} ({r['wrong_loop_closures']:.1f}) | "
            + ", ".join(f"{v:.2f}" for v in r["psi"])
            + " |"
        )
    return "\n".join(lines)


def inlier_check(seeds: int = 10, mapper: str = SLAM_MAPPER, duration_s: float = 90.0) -> dict:
    """The SLAM issue's check: 2 robots at level 0.3 in office-v0 for 90 s, seeds 0..9, each robot's share."""
    out = []
    for seed in range(seeds):
        cfg = SimConfig(
            world="office-v0",
            robot_count=2,
            noise_levels=0.3,
            seed=seed,
            duration_s=duration_s,
            mapper=mapper,
        )
        res = run_simulation(cfg)
        out.append([round(rigid_fit_inlier_share(res.truth, r.map, r.map_to_world), 4) for r in res.robots])
    return {
        "mapper": mapper,
        "seeds": seeds,
        "inlier_share": out,
        "seeds_all_at_least_0.85": sum(min(v) >= 0.85 for v in out),
    }


def picture(
    path: str, levels=(0.0, 0.5, 1.0), seed: int = 0, duration_s: float = 60.0, mapper: str = SLAM_MAPPER
) -> None:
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
                mapper=mapper,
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
    p.add_argument("--mapper", action="append", help=f"mapper id (repeatable; default {' '.join(MAPPERS)})")
    p.add_argument(
        "--inliers", action="store_true", help="only the rigid-fit check: 2 robots, level 0.3, 90 s"
    )
    args = p.parse_args()
    if args.picture:
        picture(args.picture, duration_s=args.duration, mapper=(args.mapper or [SLAM_MAPPER])[0])
        return
    if args.inliers:
        sys.stdout.write(json.dumps({m: inlier_check(mapper=m) for m in args.mapper or MAPPERS}) + "\n")
        return
    result = calibrate(args.seeds, args.duration, mappers=tuple(args.mapper or MAPPERS))
    if args.json:
        sys.stdout.write(json.dumps(result) + "\n")
    elif args.markdown:
        print(markdown(result))
    else:
        print(markdown(result))
        print(f"monotone: {result['monotone']}")


if __name__ == "__main__":
    main()
