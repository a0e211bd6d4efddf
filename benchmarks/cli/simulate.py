"""``gridmerge simulate``: run robots in a world and write their maps, the truth and the trajectories."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, app, emit_json, progress_bar
from mapping import ConfigError, GridmergeError, check_writable_dir
from sim import LaserConfig, SimConfig, make_world, run_simulation, world_ids, write_run
from sim.explore import CONTROLLERS
from sim.mappers import MAPPERS, SLAM_MAPPER


def parse_noise(text: str) -> tuple[float, ...]:
    """``"0.1,0.9"`` -> (0.1, 0.9); each value is checked to lie in [0, 1]."""
    out = []
    for part in text.split(","):
        part = part.strip()
        try:
            v = float(part)
        except ValueError:
            raise ConfigError(f"--noise takes numbers in [0, 1] separated by commas, got {text!r}") from None
        if not (math.isfinite(v) and 0.0 <= v <= 1.0):
            raise ConfigError(f"noise level must lie in [0, 1], got {part!r} in --noise {text!r}")
        out.append(v)
    return tuple(out)


@app.command()
def simulate(
    out: Annotated[Path, typer.Option("--out", help="Folder for the run's files (created if needed).")],
    world: Annotated[
        str,
        typer.Option("--world", help=f"A world id ({', '.join(world_ids())}), or a map/world YAML or image."),
    ] = str(SimConfig.world),
    robots: Annotated[int, typer.Option("--robots", help="How many robots.")] = SimConfig.robot_count,
    noise: Annotated[
        str,
        typer.Option(
            "--noise", help="Noise level in [0, 1]: one for all robots, or one per robot (0.1,0.9)."
        ),
    ] = "0.3",
    seed: Annotated[int, typer.Option("--seed", help="Seed for starts, noise and control.")] = SimConfig.seed,
    world_seed: Annotated[
        int, typer.Option("--world-seed", help="Seed of a procedural world's layout.")
    ] = SimConfig.world_seed,
    duration: Annotated[
        float, typer.Option("--duration", help="Simulated seconds (at most).")
    ] = SimConfig.duration_s,
    resolution: Annotated[
        float, typer.Option("--resolution", help="Map resolution, metres per cell.")
    ] = SimConfig.resolution_m,
    beams: Annotated[int, typer.Option("--beams", help="Laser beams per scan.")] = LaserConfig.beams,
    range_max: Annotated[
        float, typer.Option("--range-max", help="Laser range, metres.")
    ] = LaserConfig.range_max_m,
    rate: Annotated[float, typer.Option("--rate", help="Laser scans per second.")] = LaserConfig.rate_hz,
    mapper: Annotated[
        str,
        typer.Option(
            "--mapper",
            help=f"How each robot maps: {', '.join(MAPPERS)}; one for all robots, or one per robot "
            "(graph-v0,odometry-v0).",
        ),
    ] = SLAM_MAPPER,  # SLAM, as real robots map (the library's default stays odometry-v0)
    controller: Annotated[
        str, typer.Option("--controller", help=" or ".join(sorted(CONTROLLERS)) + ".")
    ] = SimConfig.controller,
    stop_coverage: Annotated[
        float,
        typer.Option("--stop-coverage", help="Stop once this share of the free space is mapped (1 = never)."),
    ] = SimConfig.stop_coverage,
    image_resolution: Annotated[
        float | None,
        typer.Option("--image-resolution", help="Metres per pixel of a world image without YAML."),
    ] = None,
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Also write a rerun recording of the run.")
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Simulate robots exploring a world; write the truth, each robot's map (own frame and world-aligned),
    run.json and the trajectories to --out."""
    levels = parse_noise(noise)
    if len(levels) not in (1, robots):
        raise ConfigError(f"--noise has {len(levels)} levels for {robots} robots; give one, or one per robot")
    mappers = tuple(m.strip() for m in mapper.split(","))
    if len(mappers) not in (1, robots):
        raise ConfigError(f"--mapper has {len(mappers)} ids for {robots} robots; give one, or one per robot")
    laser = LaserConfig(beams=beams, range_max_m=range_max, rate_hz=rate)
    cfg = SimConfig(
        world=world,
        world_seed=world_seed,
        robot_count=robots,
        noise_levels=levels,
        seed=seed,
        duration_s=duration,
        resolution_m=resolution,
        laser=laser,
        controller=controller,
        mapper=mappers,
        stop_coverage=None if stop_coverage >= 1 else stop_coverage,
        image_resolution_m=image_resolution,
    )
    # Everything that can be refused is refused before the run: the folders, then the world.
    # A folder made here and still empty when the run is refused is removed again.
    out_existed = out.exists()
    try:
        result = _run(cfg, out, rrd, world, world_seed, image_resolution)
    except GridmergeError:
        if not out_existed and out.is_dir() and not any(out.iterdir()):
            out.rmdir()
        raise
    run_path = write_run(result, out)
    summary = {
        "out": str(out),
        "run": str(run_path),
        "world": result.world.id,
        "robots": [
            {
                "name": r.name,
                "noise_level": r.noise_level,
                "known_cells": int(r.map.known.sum()),
                "mapping": r.mapping,
            }
            for r in result.robots
        ],
        "sim_time_s": result.sim_time_s,
        "coverage": result.coverage,
        "wall_s": result.timing["wall_s"],
        "real_time_factor": result.timing["real_time_factor"],
        "rrd": None if rrd is None else str(rrd),
    }
    if json_out:
        emit_json(summary)
        return
    typer.echo(
        f"{result.world.id}: {len(result.robots)} robots, {result.sim_time_s:.1f} s simulated in "
        f"{result.timing['wall_s']:.1f} s ({result.timing['real_time_factor']:.0f}x), "
        f"coverage {result.coverage:.0%} -> {out}"
    )


def _run(cfg, out: Path, rrd: Path | None, world, world_seed: int, image_resolution):
    """Check the output folders and the world, then simulate (with a progress bar)."""
    check_writable_dir(out)
    if rrd is not None:
        check_writable_dir(rrd.parent if str(rrd.parent) else Path("."))
    make_world(world, world_seed, image_resolution_m=image_resolution)
    with progress_bar("simulating", 1000) as bar:
        done = [0]

        def progress(frac: float) -> None:
            n = int(frac * 1000)
            if n > done[0]:
                bar(n - done[0])
                done[0] = n

        if rrd is None:
            result = run_simulation(cfg, progress)
        else:
            from benchmarks.bench.recording import Recorder, SimRecorder

            with Recorder(rrd, "gridmerge-simulate") as rec:
                result = run_simulation(cfg, progress, SimRecorder(rec))
    return result
