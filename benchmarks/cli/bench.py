"""``gridmerge bench``: the merge benchmark, gridmerge's main job."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.bench.executors import EXECUTORS
from benchmarks.bench.runner import DEFAULT_OUT, BenchConfig
from benchmarks.bench.scenarios import PRESETS
from benchmarks.cli.app import JsonOpt, app, emit_json, err_console, progress_bar


@app.command()
def bench(
    preset: Annotated[
        str, typer.Option(help=f"Sweep size: {', '.join(PRESETS)} (quick: a few minutes on 2 cores).")
    ] = BenchConfig.preset,
    out: Annotated[
        Path, typer.Option("--out", help="Results folder (resumed if it holds a run).")
    ] = DEFAULT_OUT,
    rrd: Annotated[
        Path | None,
        typer.Option(help="Rerun recording to write (default OUT/bench.rrd; --no-rrd for none)."),
    ] = None,
    no_rrd: Annotated[bool, typer.Option("--no-rrd", help="Write no recording.")] = False,
    record_trials: Annotated[
        int, typer.Option(help="Record the first N trials (keeps files small).")
    ] = BenchConfig.record_trials,
    scenario: Annotated[
        list[str] | None, typer.Option("--scenario", help="Only these scenario ids (repeatable).")
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Master seed; every trial's seeds derive from it.")
    ] = BenchConfig.seed,
    estimate: Annotated[
        bool,
        typer.Option("--estimate", help="Estimate the transforms from the maps instead of the true ones."),
    ] = False,
    estimator: Annotated[
        str | None,
        typer.Option(
            "--estimator",
            help="With --estimate: a built-in estimator id or a plug-in (module:attribute, "
            "file.py:attribute, or a gridmerge.estimators entry point; see docs/merge.md). "
            "Default: sweep-v0.",
        ),
    ] = None,
    executor: Annotated[
        str, typer.Option(help=f"{' or '.join(EXECUTORS)} (a process pool, or a Ray cluster).")
    ] = EXECUTORS[0],
    workers: Annotated[int, typer.Option(help="Parallel trials.")] = 2,
    address: Annotated[str | None, typer.Option(help="Ray cluster address (with --executor ray).")] = None,
    fresh: Annotated[
        bool, typer.Option("--fresh", help="Discard results already in OUT and start over.")
    ] = False,
    json_out: JsonOpt = False,
) -> None:
    """Compare the merge rules (naive, max, weighted, reject, oracle) against the truth.

    Each trial simulates a team, scores every robot map with the default
    quality model, merges with every rule and measures ψ to the true map.
    Results go to OUT/trials.csv (one row per trial and rule, written after
    every trial, so a rerun resumes), OUT/summary.md and two plots; the
    recording opens with ``rerun OUT/bench.rrd``.
    """
    from benchmarks.bench.runner import run_bench

    cfg = BenchConfig(
        preset=preset,
        seed=seed,
        scenarios=tuple(scenario) if scenario else None,
        estimate=estimate,
        estimator=estimator,
        record_trials=record_trials,
    )
    rrd_path = None if no_rrd else (rrd or out / "bench.rrd")
    with progress_bar("trials", None) as advance:
        outcome = run_bench(
            cfg,
            out,
            executor=executor,
            workers=workers,
            address=address,
            rrd=rrd_path,
            fresh=fresh,
            progress=advance,
            total=advance.set_total,
        )
    if json_out:
        emit_json(
            {
                "out": str(outcome.out_dir),
                "ran": outcome.ran,
                "skipped": outcome.skipped,
                "files": {k: str(v) for k, v in outcome.files.items()},
            }
        )
        return
    typer.echo(outcome.summary_md)
    if outcome.skipped:
        err_console.print(f"resumed: {outcome.skipped} finished trials reused, {outcome.ran} run")
    typer.echo(f"results: {outcome.out_dir}/ (trials.csv, summary.md, plots)")
    if "recording" in outcome.files:
        typer.echo(
            f"recording: {outcome.files['recording']}  (open it with: rerun {outcome.files['recording']})"
        )
