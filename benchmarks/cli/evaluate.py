"""``gridmerge eval quality`` and ``gridmerge eval labels``: the evaluation reports."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, app, emit_json, progress_bar
from benchmarks.eval.config import LOCALISATIONS, LabelStudyConfig, QualityEvalConfig

eval_app = typer.Typer(
    name="eval",
    help="Evaluation reports: map quality on held-out worlds, and what the label definition allows.",
    no_args_is_help=True,
)
app.add_typer(eval_app)


@eval_app.command("quality")
def quality_report(
    out: Annotated[Path, typer.Option("--out", help="Folder for the report and its figures.")] = Path(
        "gridmerge-results/quality_eval"
    ),
    model: Annotated[
        Path | None, typer.Option("--model", help="A checkpoint (default: the shipped one).")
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
    Writes OUT/report.md, OUT/report.json, OUT/score_vs_psi.png and OUT/heatmaps/.
    """
    from benchmarks.eval.quality import held_out_count, markdown, run

    config = QualityEvalConfig(runs_per_level=runs_per_level, duration_s=duration)
    command = f"gridmerge eval quality --runs-per-level {runs_per_level} --duration {duration:g}"
    if model is not None:
        command += f" --model {model}"
    with progress_bar("held-out maps", held_out_count(runs_per_level)) as advance:
        summary = run(config, out, model_path=model, command=command, progress=advance)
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
