"""``gridmerge bench``: the merge benchmark, gridmerge's main job."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.bench.executors import EXECUTORS
from benchmarks.bench.runner import DEFAULT_OUT, BenchConfig
from benchmarks.bench.scenarios import PRESETS
from benchmarks.cli.app import JsonOpt, ModelOpt, app, emit_json, err_console, progress_bar
from merge.align import DEFAULT_ESTIMATOR
from quality.model import SHIPPED_MODELS

bench_app = typer.Typer(name="bench", rich_markup_mode=None)
app.add_typer(bench_app)


@bench_app.callback(invoke_without_command=True)
def bench(
    ctx: typer.Context,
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
        typer.Option(
            "--estimate",
            help="Place every scenario's maps with estimators (--estimator, default "
            f"{DEFAULT_ESTIMATOR}) instead of the true transforms. Scenarios of unknown poses "
            "(unknown-poses-v0, -v1, -v2) always do.",
        ),
    ] = False,
    estimator: Annotated[
        list[str] | None,
        typer.Option(
            "--estimator",
            help="An estimator to run beside the scenarios' own (repeatable): a built-in id or a "
            "plug-in (module:attribute, file.py:attribute, or a gridmerge.estimators entry point; "
            "see docs/merge.md). Each one gets its own trials, on the same seeds.",
        ),
    ] = None,
    method: Annotated[
        list[str] | None,
        typer.Option(
            "--method",
            help="A merge-rule plug-in to run beside the built-in rules (repeatable): module:attribute, "
            "file.py:attribute, or a gridmerge.rules entry point (see docs/merge.md).",
        ),
    ] = None,
    model: ModelOpt = None,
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
    """Compare the merge rules (naive, max, weighted, reject, prune, oracle) and estimators with the truth.

    Each trial simulates a team, scores every robot map with the quality
    model (the default, or --model), merges with every rule and measures ψ to
    the true map.
    Where poses are unknown, each estimator places the maps in a trial of its
    own, and the summary counts right, wrong and refused placements.
    Results go to OUT/trials.csv (one row per trial and rule, written after
    every trial, so a rerun resumes), OUT/summary.md and two plots; the
    recording opens with ``rerun OUT/bench.rrd``.

    ``gridmerge bench export DIR`` writes the cases for other tools and
    ``gridmerge bench import DIR MERGED`` judges their merges on the same tables.
    """
    if ctx.invoked_subcommand is not None:
        return
    from benchmarks.bench.runner import run_bench

    cfg = BenchConfig(
        preset=preset,
        seed=seed,
        scenarios=tuple(scenario) if scenario else None,
        estimate=estimate,
        estimators=tuple(estimator or ()),
        methods=tuple(method or ()),
        record_trials=record_trials,
        # A checkpoint by its absolute path, so that workers anywhere and a resume from elsewhere find it.
        model=None if model is None else str(model) if str(model) in SHIPPED_MODELS else str(model.resolve()),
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


@bench_app.command("export")
def export(
    out: Annotated[Path, typer.Argument(help="An empty folder for the cases and their manifest.")],
    preset: Annotated[str, typer.Option(help=f"Which trials: {', '.join(PRESETS)}.")] = "smoke",
    scenario: Annotated[
        list[str] | None, typer.Option("--scenario", help="Only these scenario ids (repeatable).")
    ] = None,
    seed: Annotated[int, typer.Option(help="Master seed, as for the benchmark.")] = BenchConfig.seed,
    workers: Annotated[int, typer.Option(min=1, help="Parallel simulations.")] = 2,
    json_out: JsonOpt = False,
) -> None:
    """Write a frozen set of cases: the benchmark's simulations, for other merging tools.

    Per case (one per simulation of the preset, on the benchmark's seeds):
    CASE/robot_K.yaml + .pgm (each robot's map in its own frame, as a robot
    publishes it), CASE/truth.yaml + .pgm, and in OUT/manifest.json every map's
    true transform into map 0's frame. A tool such as ROS multirobot_map_merge
    merges each case and writes MERGED/CASE.yaml in map 0's frame; then
    ``gridmerge bench import OUT MERGED`` judges those merges.
    """
    from benchmarks.bench.cases import case_specs, export_cases

    with progress_bar(
        "cases", len(case_specs(preset, seed, tuple(scenario) if scenario else None))
    ) as advance:
        manifest = export_cases(
            out,
            preset=preset,
            seed=seed,
            scenarios=tuple(scenario) if scenario else None,
            workers=workers,
            progress=advance,
        )
    if json_out:
        emit_json({"out": str(out), "cases": len(manifest["cases"])})
        return
    typer.echo(f"{len(manifest['cases'])} cases in {out}/ (manifest.json; merges go in MERGED/CASE.yaml)")


@bench_app.command("import")
def import_(
    cases: Annotated[Path, typer.Argument(help="A folder written by `gridmerge bench export`.")],
    merged: Annotated[
        Path, typer.Argument(help="The tool's merges: MERGED/CASE.yaml (map_server files, map 0's frame).")
    ],
    name: Annotated[str, typer.Option("--name", help="The tool's name in the tables.")] = "external",
    out: Annotated[Path, typer.Option("--out", help="Folder for trials.csv and summary.md.")] = Path(
        "gridmerge-results/import"
    ),
    json_out: JsonOpt = False,
) -> None:
    """Judge another tool's merges of an exported case set on the benchmark's tables.

    ψ over the cells some input observed, every input placed by its true
    transform, as the benchmark judges its own rules; a case with no merge
    counts as refused (robot 0's map alone). Writes OUT/trials.csv and OUT/summary.md.
    """
    from benchmarks.bench.cases import import_merges

    rows, md = import_merges(cases, merged, name, out)
    if json_out:
        emit_json({"out": str(out), "cases": len(rows), "merged": sum(r["merged"] for r in rows)})
        return
    typer.echo(md)
