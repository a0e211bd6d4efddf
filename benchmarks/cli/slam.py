"""``gridmerge slam``: map a recorded laser log with the simulator's mappers (the SLAM of real robots)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, app, emit_json, progress_bar
from sim.mappers import MAPPERS, SLAM_MAPPER

#: Readings beyond this are no return: the Freiburg logs' SICK LMS is not trusted further
#: (Intel's longest reading is 26.4 m; its no-return value is 81.83 m).
LOG_RANGE_MAX_M = 30.0

LogArg = Annotated[
    Path, typer.Argument(help="A CARMEN log (.clf, or .clf.bz2): FLASER or ROBOTLASER1 lines.")
]
MapperOpt = Annotated[str, typer.Option("--mapper", help=f"{' | '.join(MAPPERS)}.")]
RangeOpt = Annotated[
    float,
    typer.Option("--range-max", min=0.5, max=100.0, help="Readings beyond this (m) count as no return."),
]


SetOpt = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        metavar="KEY=VALUE",
        help="Replace a SLAM setting (a mapping.slam.SlamConfig field, e.g. motion_cost=0.1); repeatable.",
    ),
]


def parse_settings(pairs: list[str] | None) -> dict[str, str]:
    """``["a=1", "b=2"]`` as ``{"a": "1", "b": "2"}``; a pair without ``=`` is a :class:`ConfigError`."""
    from mapping import ConfigError

    settings = {}
    for pair in pairs or ():
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set needs KEY=VALUE, got {pair!r}")
        settings[key.strip()] = value.strip()
    return settings


def map_recorded_log(
    log_path: Path,
    mapper: str,
    range_max_m: float,
    *,
    out: Path | None = None,
    settings: dict[str, str] | None = None,
):
    """Read a log and run a mapper over it, with a progress bar; returns the log and the mapping.

    Everything that can be refused is refused before the mapping: the mapper id and its
    settings, the log, and the output folder ``out`` (made only once the log has been read).
    """
    from mapping import ConfigError, check_writable_dir
    from mapping.carmen import read_carmen
    from mapping.slam import SlamConfig, with_settings
    from sim.mappers import check_mapper, map_log

    check_mapper(mapper)
    if settings:
        if mapper == "odometry-v0":
            raise ConfigError(f"--set changes SLAM settings; {mapper} has none")
        with_settings(SlamConfig(range_max_m=range_max_m), settings)  # refused before anything is written
    log = read_carmen(log_path)
    if out is not None:
        check_writable_dir(out)
    with progress_bar(f"{mapper} on {len(log)} scans", len(log)) as advance:
        return log, map_log(log, mapper, range_max_m=range_max_m, settings=settings, progress=advance)


@app.command()
def slam(
    log: LogArg,
    out: Annotated[Path, typer.Option("--out", help="Folder for map.{pgm,yaml} and trajectory.csv.")],
    mapper: MapperOpt = SLAM_MAPPER,
    range_max: RangeOpt = LOG_RANGE_MAX_M,
    set_: SetOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """Map a recorded laser log with the same mapper as the simulator.

    Writes OUT/map.pgm and OUT/map.yaml, and OUT/trajectory.csv (timestamp,x,y,yaw:
    one row per laser scan of the log, in the map frame, which starts at the
    first odometry pose; a scan that was not a keyframe gets the pose the front
    end estimated for it).
    """
    from mapping import atomic_write_bytes, crop_unknown, write_map

    recorded, result = map_recorded_log(log, mapper, range_max, out=out, settings=parse_settings(set_))
    map_path = out / "map.yaml"
    write_map(crop_unknown(result.grid, margin_cells=4), map_path)
    rows = ["timestamp,x,y,yaw"] + [
        f"{t:.6f},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}" for t, p in zip(result.t_s, result.poses, strict=True)
    ]
    traj_path = out / "trajectory.csv"
    atomic_write_bytes(traj_path, ("\n".join(rows) + "\n").encode())
    summary = {"log": str(log), "scans": len(recorded), "map": str(map_path), "trajectory": str(traj_path)}
    summary.update(result.stats)
    if json_out:
        emit_json(summary)
        return
    typer.echo(
        f"{log}: {len(recorded)} scans mapped with {mapper} -> {map_path}, {traj_path}"
        + (
            f" ({result.stats['keyframes']} keyframes, {result.stats['loop_closures']} loop closures, "
            f"{result.stats['fallbacks']} odometry fallbacks)"
            if "keyframes" in result.stats
            else ""
        )
    )
