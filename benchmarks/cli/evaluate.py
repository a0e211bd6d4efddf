"""``gridmerge eval quality`` and ``gridmerge eval labels``: the evaluation reports."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, ModelOpt, app, emit_json, progress_bar
from benchmarks.cli.slam import (
    LOG_RANGE_MAX_M,
    LogArg,
    MapperOpt,
    RangeOpt,
    SetOpt,
    map_recorded_log,
    parse_settings,
)
from benchmarks.eval.config import (
    LOCALISATIONS,
    AlignEvalConfig,
    LabelStudyConfig,
    QualityEvalConfig,
    RealismConfig,
    RuleStudyConfig,
)
from sim.mappers import SLAM_MAPPER

eval_app = typer.Typer(
    name="eval",
    help="Evaluation reports: map quality on held-out worlds, what the labels allow, SLAM on real "
    "logs, simulated maps against real ones, alignment confidence, what merge rules could gain.",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(eval_app)


@eval_app.command("quality")
def quality_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for the report and its figures.")] = Path(
        "gridmerge-results/quality_eval"
    ),
    model: ModelOpt = None,
    compare: Annotated[
        Path | None,
        typer.Option(
            "--compare",
            help="A second model (checkpoint or shipped id), judged on the same maps beside the first.",
        ),
    ] = None,
    runs_per_level: Annotated[
        int, typer.Option("--runs-per-level", min=1, help="Held-out runs per world and noise level.")
    ] = QualityEvalConfig.runs_per_level,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Simulated seconds per held-out run.")
    ] = QualityEvalConfig.duration_s,
    json_out: JsonOpt = False,
) -> None:
    """The quality model on held-out worlds (seeds >= 1,000,000) and on the real maps.

    Reports fragment accuracy against the auto-labels (overall, per noise level
    and per ψ_loc band), the Spearman correlation of the map score and of each
    no-reference baseline with ψ, and every real map's score and heatmap.
    With --compare, a second model judges the same maps and the report opens
    with the two side by side. Writes OUT/report.md, OUT/report.json,
    OUT/score_vs_psi.png and OUT/heatmaps/ (and OUT/heatmaps-compared/).
    """
    from benchmarks.eval.quality import held_out_count, markdown, run

    config = QualityEvalConfig(runs_per_level=runs_per_level, duration_s=duration)
    command = f"gridmerge eval quality --runs-per-level {runs_per_level} --duration {duration:g}"
    if model is not None:
        command += f" --model {model}"
    if compare is not None:
        command += f" --compare {compare}"
    with progress_bar("held-out maps", held_out_count(runs_per_level)) as advance:
        summary = run(config, out, model_path=model, compare_path=compare, command=command, progress=advance)
    if json_out:
        emit_json({k: v for k, v in summary.items() if k != "held_out"})
        return
    typer.echo(markdown(summary), nl=False)


@eval_app.command("labels")
def label_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for label_study.md and .json.")] = Path(
        "gridmerge-results/label_study"
    ),
    maps: Annotated[
        int, typer.Option("--maps", min=3, help="Training runs (2 robots each).")
    ] = LabelStudyConfig.maps,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Dataset seed (< 1,000,000).")
    ] = LabelStudyConfig.seed,
    per_map: Annotated[
        int, typer.Option("--per-map", min=1, help="Random fragments per robot map.")
    ] = LabelStudyConfig.per_map,
    epochs: Annotated[
        int, typer.Option("--epochs", min=1, help="QualityNet epochs per variant.")
    ] = LabelStudyConfig.epochs,
    variant: Annotated[
        list[str] | None,
        typer.Option(
            "--variant",
            help="Label search SHIFT_CELLS:TURN_DEG, repeatable "
            f"(default: {' '.join(LabelStudyConfig.variants)}).",
        ),
    ] = None,
    runs_per_level: Annotated[
        int, typer.Option("--runs-per-level", min=1, help="Held-out runs per world and noise level.")
    ] = LabelStudyConfig.runs_per_level,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Simulated seconds per held-out run.")
    ] = LabelStudyConfig.duration_s,
    localisation: Annotated[
        str,
        typer.Option(
            "--localisation",
            help=f"{' or '.join(LOCALISATIONS)}: the levels' drift and pose jumps, or scan noise only.",
        ),
    ] = LabelStudyConfig.localisation,
    big: Annotated[bool, typer.Option("--big", help="Also train the large CNN (minutes per epoch).")] = False,
    big_epochs: Annotated[
        int, typer.Option("--big-epochs", min=1, help="Epochs of the large CNN.")
    ] = LabelStudyConfig.big_epochs,
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Simulations run side by side.")
    ] = LabelStudyConfig.workers,
    json_out: JsonOpt = False,
) -> None:
    """How the label definition bounds the quality figures: one small model per label variant.

    For each variant, labels one training set, trains QualityNet on it, and
    reports on held-out maps the model's accuracy, ρ(score, ψ), and ρ of the
    share of good labels against ψ: the ceiling that any model of those labels
    meets. Writes OUT/label_study.md and OUT/label_study.json.
    """
    from benchmarks.eval.labels import markdown, run

    config = LabelStudyConfig(
        maps=maps,
        seed=seed,
        per_map=per_map,
        epochs=epochs,
        variants=tuple(variant) if variant else LabelStudyConfig.variants,
        runs_per_level=runs_per_level,
        duration_s=duration,
        localisation=localisation,
        big=big,
        big_epochs=big_epochs,
        workers=workers,
    )
    with progress_bar("label variants", len(config.variants)) as advance:
        summary = run(config, out, command=config.command(), progress=advance)
    if json_out:
        emit_json(summary)
        return
    typer.echo(markdown(summary), nl=False)


@eval_app.command("rules")
def rule_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for rule_study.md and .json.")] = Path(
        "gridmerge-results/rule_study"
    ),
    trials_per_world: Annotated[
        int, typer.Option("--trials-per-world", min=1, help="Trials per scenario and world.")
    ] = RuleStudyConfig.trials_per_world,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Simulated seconds each robot explores.")
    ] = RuleStudyConfig.duration_s,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Master seed of the trials.")] = 0,
    scenarios: Annotated[
        list[str] | None,
        typer.Option(
            "--scenario",
            help="A scenario with true poses; repeat for several. Default: hetero-pair-v2, "
            "homo-pair-v2 and team4-v2, the quick benchmark's.",
        ),
    ] = None,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Trials run side by side.")] = 2,
    json_out: JsonOpt = False,
) -> None:
    """What any merge rule could gain over max, on training-side seeds (below 1,000,000).

    Replays the quick benchmark's true-pose scenarios on seeds it never uses and
    judges every rule by its masked ψ, beside two references that know the
    truth: `choice` (the right reading wherever several maps know a cell) and
    `drop` (also every wrong reading made unknown). Also runs the weighted vote
    over a grid of its parameters and prune over its thresholds, to tune them
    here and never on the benchmark's seeds. Writes OUT/rule_study.md and .json.
    """
    from benchmarks.eval.rules import markdown, run, specs

    config = RuleStudyConfig(
        trials_per_world=trials_per_world,
        duration_s=duration,
        seed=seed,
        scenarios=tuple(scenarios) if scenarios else RuleStudyConfig.scenarios,
        workers=workers,
    )
    with progress_bar("trials", len(specs(config))) as advance:
        summary = run(config, out, progress=advance)
    if json_out:
        emit_json({k: v for k, v in summary.items() if k != "rows"})
        return
    typer.echo(markdown(summary), nl=False)


@eval_app.command("realism")
def realism_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for realism.md, .json and .png.")] = Path(
        "gridmerge-results/realism"
    ),
    seeds_per_world: Annotated[
        int, typer.Option("--seeds-per-world", min=1, help="Runs per world and noise level.")
    ] = RealismConfig.seeds_per_world,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Simulated seconds per run.")
    ] = RealismConfig.duration_s,
    workers: Annotated[
        int, typer.Option("--workers", min=1, help="Simulations run side by side.")
    ] = RealismConfig.workers,
    docs: Annotated[
        Path | None,
        typer.Option(
            "--docs",
            help="Also write the table into this Markdown file (between its realism markers), "
            "and the picture into images/ beside it, e.g. docs/sim.md.",
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Simulated maps of the lived-in worlds beside the real SLAM maps, in figures that need no truth.

    One robot per run, the default mapper, noise levels 0, 0.5 and 1, evaluation
    seeds. Every map at 0.05 m: occupied share, wall thickness, specks, spikes and
    open space (see mapping.appearance). The target: the real maps' median of each
    figure lies between the smallest and largest per-level median of the
    simulated maps. Writes OUT/realism.md, OUT/realism.json and OUT/realism.png.
    """
    from benchmarks.eval.realism import jobs, markdown, run

    config = RealismConfig(seeds_per_world=seeds_per_world, duration_s=duration, workers=workers)
    with progress_bar("simulated maps", len(jobs(config))) as advance:
        summary = run(config, out, docs=docs, progress=advance)
    if json_out:
        emit_json(summary)
        return
    typer.echo(markdown(summary, str(out / "realism.png")), nl=False)


@eval_app.command("align")
def align_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for the report, its figure and cases.")] = Path(
        "gridmerge-results/align_eval"
    ),
    seeds_per_world: Annotated[
        int, typer.Option("--seeds-per-world", min=1, help="Simulated teams (three robots) per world.")
    ] = AlignEvalConfig.seeds_per_world,
    duration: Annotated[
        float, typer.Option("--duration", min=1.0, help="Simulated seconds per team.")
    ] = AlignEvalConfig.duration_s,
    estimators: Annotated[
        list[str] | None,
        typer.Option(
            "--estimator",
            help="An estimator id or plug-in (module:callable, file.py:callable); repeat for "
            "several. Default: sweep-v3, sweep-v2, sweep-v1, sweep-v0 and orb-v0.",
        ),
    ] = None,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Seed of the copies' turns and shifts.")] = 0,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Cases run side by side.")] = 2,
    docs: Annotated[
        Path | None,
        typer.Option(
            "--docs",
            help="Also write the report into this Markdown file (between its align-eval markers), "
            "and the figure into images/ beside it, e.g. docs/merge.md.",
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """How far the alignment confidence can be trusted, on a labelled set of map pairs.

    Simulated pairs (three robots per team, graph-v1, over plain and lived-in
    worlds), turned and shifted copies and windows of the real maps, pairs that
    must be refused (different buildings, windows that do not overlap) and
    cross-SLAM pairs of one real place (judged by consistency). Split by world
    and by real place into a calibration and a test part: the confidence model
    is fitted and the threshold chosen on the first, and judged on the second.
    Writes OUT/align_eval.md, .json and .png.
    """
    from benchmarks.eval.align import jobs, markdown, run
    from merge.align import resolve_estimator

    chosen = tuple(estimators) if estimators else AlignEvalConfig.estimators
    for name in chosen:
        resolve_estimator(name)  # a bad id or plug-in fails here, before any work
    config = AlignEvalConfig(
        seeds_per_world=seeds_per_world, duration_s=duration, estimators=chosen, seed=seed, workers=workers
    )
    with progress_bar("alignment cases", len(jobs(config))) as advance:
        summary = run(config, out, docs=docs, progress=advance)
    if json_out:
        emit_json({k: v for k, v in summary.items() if k != "rows"})
        return
    typer.echo(markdown(summary, str(out / "align_eval.png")), nl=False)


@eval_app.command("slam")
def slam_report(
    log: LogArg,
    relations: Annotated[
        Path, typer.Argument(help="The benchmark's relations (t1 t2 x y z roll pitch yaw).")
    ],
    mapper: MapperOpt = SLAM_MAPPER,
    range_max: RangeOpt = LOG_RANGE_MAX_M,
    set_: SetOpt = None,
    trajectory: Annotated[
        Path | None,
        typer.Option(
            "--trajectory", help="Score this trajectory.csv of `gridmerge slam` instead of mapping."
        ),
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """SLAM accuracy as the Freiburg benchmark measures it (Kümmerle et al. 2009).

    For every relation, the error of the estimated relative pose between its
    two scans against the true one: the mean ± standard deviation of the
    absolute translational (m) and rotational (°) errors, and of their squares.
    """
    import numpy as np

    from mapping.carmen import read_relations, relation_errors

    settings = parse_settings(set_)
    rel = read_relations(relations)
    if trajectory is None:
        _, result = map_recorded_log(log, mapper, range_max, settings=settings)
        t_s, poses, stats = result.t_s, result.poses, result.stats
    else:
        t_s, poses, stats = *_read_trajectory(trajectory), {"trajectory": str(trajectory)}
    trans, rot = relation_errors(t_s, poses, rel)
    rot_deg = np.degrees(rot)
    figures = {
        "relations": len(trans),
        "translation_m": {"mean": float(trans.mean()), "std": float(trans.std())},
        "rotation_deg": {"mean": float(rot_deg.mean()), "std": float(rot_deg.std())},
        "translation_sq_m2": {"mean": float((trans**2).mean()), "std": float((trans**2).std())},
        "rotation_sq_deg2": {"mean": float((rot_deg**2).mean()), "std": float((rot_deg**2).std())},
    }
    out = {
        "log": str(log),
        "relations_file": str(relations),
        "mapper": mapper,
        "settings": settings,
        **figures,
        "mapping": stats,
    }
    if json_out:
        emit_json(out)
        return
    t, r = figures["translation_m"], figures["rotation_deg"]
    t2, r2 = figures["translation_sq_m2"], figures["rotation_sq_deg2"]
    what = (
        f"{mapper}{''.join(f' {k}={v}' for k, v in settings.items())}" if trajectory is None else trajectory
    )
    typer.echo(f"{len(trans)} relations; {what}")
    typer.echo(
        f"  translation  {t['mean']:.4f} ± {t['std']:.4f} m     squared {t2['mean']:.5f} ± {t2['std']:.5f} m²"
    )
    typer.echo(
        f"  rotation     {r['mean']:.3f} ± {r['std']:.3f} °     squared {r2['mean']:.3f} ± {r2['std']:.3f} °²"
    )


def _read_trajectory(path: Path):
    """``timestamp,x,y,yaw`` rows of a ``gridmerge slam`` trajectory."""
    import numpy as np

    from mapping import MapFormatError

    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as exc:
        raise MapFormatError(f"not a timestamp,x,y,yaw trajectory ({exc})", path=path) from None
    if data.shape[1] != 4 or not np.all(np.isfinite(data)):
        raise MapFormatError(f"a trajectory needs 4 finite columns, got {data.shape[1]}", path=path)
    return data[:, 0], data[:, 1:]
