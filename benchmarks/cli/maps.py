"""``gridmerge info`` and ``gridmerge metric``: look at maps and compare them against a truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, MaxCellsOpt, ResolutionOpt, app, emit_json, load_user_map
from mapping import DEFAULT_MAX_CELLS, Pose2, resample_onto
from quality.metrics import acceptance_index, picture_distance

MapArg = Annotated[Path, typer.Argument(help="A ROS map YAML, or a PGM/PNG with --resolution.")]


@app.command()
def info(
    map_path: MapArg,
    resolution: ResolutionOpt = None,
    max_cells: MaxCellsOpt = DEFAULT_MAX_CELLS,
    json_out: JsonOpt = False,
) -> None:
    """Size, resolution, origin and the known, occupied and free fractions of a map."""
    grid = load_user_map(map_path, resolution_m=resolution, max_cells=max_cells)
    h, w = grid.shape
    out = {
        "map": str(map_path),
        "width": w,
        "height": h,
        "resolution_m": grid.resolution_m,
        "origin": list(grid.origin),
        "size_m": list(grid.spec.size_m),
        **grid.fractions(),
    }
    if json_out:
        emit_json(out)
        return
    typer.echo(
        f"{map_path}: {w} x {h} cells at {grid.resolution_m:g} m "
        f"({out['size_m'][0]:.2f} x {out['size_m'][1]:.2f} m), origin {tuple(grid.origin)}"
    )
    typer.echo(f"  known {out['known']:.2%}  occupied {out['occupied']:.2%}  free {out['free']:.2%}")


@app.command()
def metric(
    truth: Annotated[Path, typer.Argument(help="The true map (YAML).")],
    test: Annotated[Path, typer.Argument(help="The map to judge (YAML).")],
    resolution: ResolutionOpt = None,
    max_cells: MaxCellsOpt = DEFAULT_MAX_CELLS,
    json_out: JsonOpt = False,
) -> None:
    """The picture distance ψ (Varsadan/Birk-Carpin) of TEST against TRUTH, and ω.

    When TEST's grid differs from TRUTH's, TEST is resampled onto TRUTH's grid
    through the YAML origins (nearest cell; class-aware when coarsening).
    """
    grid_true = load_user_map(truth, resolution_m=resolution, max_cells=max_cells)
    grid_test = load_user_map(test, resolution_m=resolution, max_cells=max_cells)
    resampled = grid_test.spec != grid_true.spec
    if resampled:
        grid_test = resample_onto(grid_test, grid_true.spec, Pose2(0.0, 0.0, 0.0))
    psi = picture_distance(grid_true, grid_test)
    out = {**psi.as_dict(), "omega": acceptance_index(grid_true, grid_test), "resampled": resampled}
    if json_out:
        emit_json(out)
        return
    note = " (TEST resampled onto TRUTH's grid)" if resampled else ""
    typer.echo(f"psi = {psi.psi_cells:.4f} cells = {psi.psi_m:.4f} m{note}")
    for k, v in psi.terms.items():
        typer.echo(f"  {k:<24} {v:.4f}")
    typer.echo(f"omega = {out['omega']:.4f}")
