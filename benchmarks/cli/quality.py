"""``gridmerge fragments``, ``gridmerge train`` and ``gridmerge score``: the map-quality commands."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from benchmarks.bench.executors import EXECUTORS
from benchmarks.cli.app import (
    JsonOpt,
    MaxCellsOpt,
    ModelOpt,
    ResolutionOpt,
    app,
    emit_json,
    load_user_map,
    progress_bar,
)
from benchmarks.data.fragments import TRAINING_WORLDS, FragmentsConfig
from mapping import DEFAULT_MAX_CELLS
from quality.train import DEVICES, TrainConfig


@app.command()
def fragments(
    out: Annotated[Path, typer.Option("--out", help="Folder for the shards and manifest.json.")],
    maps: Annotated[
        int, typer.Option("--maps", min=3, help="Simulation runs, over all splits.")
    ] = FragmentsConfig.maps,
    seed: Annotated[
        int, typer.Option("--seed", min=0, help="Dataset seed (< 1,000,000).")
    ] = FragmentsConfig.seed,
    workers: Annotated[int, typer.Option("--workers", min=1, help="Simulations run side by side.")] = 1,
    executor: Annotated[
        str, typer.Option("--executor", help=f"{' or '.join(EXECUTORS)} (a process pool, or a Ray cluster).")
    ] = EXECUTORS[0],
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address (with ray).")] = None,
    per_map: Annotated[
        int, typer.Option("--per-map", min=1, help="Random fragments per robot map.")
    ] = FragmentsConfig.per_map,
    robots: Annotated[int, typer.Option("--robots", min=1, help="Robots per run.")] = FragmentsConfig.robots,
    duration: Annotated[
        float, typer.Option("--duration", help="Simulated seconds per run.")
    ] = FragmentsConfig.duration_s,
    world: Annotated[
        list[str] | None,
        typer.Option(
            "--world",
            help=f"World id to use (repeatable; default: the lived-in worlds, {', '.join(TRAINING_WORLDS)}).",
        ),
    ] = None,
    mapper: Annotated[
        str,
        typer.Option("--mapper", help="The robots' mapper (see `gridmerge simulate --help`)."),
    ] = FragmentsConfig.mapper,
    balance: Annotated[bool, typer.Option("--balance", help="Keep as many poor as good fragments.")] = False,
    source: Annotated[
        str,
        typer.Option(
            "--source", help="'sim' (simulate) or 'synthetic' (defects painted on true maps; for tests)."
        ),
    ] = FragmentsConfig.source,
    max_shift: Annotated[
        int,
        typer.Option(
            "--max-shift",
            min=0,
            max=32,
            help="Label shift search, each way (cells; 0: off; see docs/quality.md).",
        ),
    ] = FragmentsConfig.max_shift_cells,
    max_turn: Annotated[
        float,
        typer.Option(
            "--max-turn",
            min=0.0,
            max=45.0,
            help="Label turn search, each way (degrees; 0: off).",
        ),
    ] = FragmentsConfig.max_turn_deg,
    json_out: JsonOpt = False,
) -> None:
    """Simulate maps across worlds and noise levels, auto-label their fragments, write shards.

    Splits are by world (disjoint world seeds); seeds >= 1,000,000 are reserved
    for evaluation. Writes OUT/{train,val,test}-NNN.npz and OUT/manifest.json.
    """
    from benchmarks.data.fragments import generate, plan_jobs
    from sim.worlds import world_ids

    config = FragmentsConfig(
        maps=maps,
        seed=seed,
        per_map=per_map,
        robots=robots,
        duration_s=duration,
        worlds=tuple(world or ()),
        mapper=mapper,
        balance=balance,
        source=source,
        max_shift_cells=max_shift,
        max_turn_deg=max_turn,
    )
    unknown = sorted(set(config.worlds) - set(world_ids()))
    if unknown:
        from mapping import unknown_name
        from sim.worlds import WorldError

        raise WorldError(unknown_name("world", unknown[0], world_ids()))
    with progress_bar("simulating and labelling", len(plan_jobs(config))) as advance:
        manifest = generate(
            config, out, executor=executor, workers=workers, address=address, progress=advance
        )
    summary = {s: {k: v for k, v in d.items() if k != "shards"} for s, d in manifest["splits"].items()}
    if json_out:
        emit_json({"out": str(out), "splits": summary, "label_balance": manifest["label_balance"]})
        return
    for split, d in summary.items():
        typer.echo(
            f"{split}: {d['fragments']} fragments ({d['good']} good) from {d['maps']} maps of {d['worlds']}"
        )
    typer.echo(f"wrote {out / 'manifest.json'}")


@app.command()
def train(
    data: Annotated[Path, typer.Option("--data", help="A folder made by `gridmerge fragments`.")],
    out: Annotated[Path, typer.Option("--out", help="Checkpoint to write (.pt); the curves go beside it.")],
    seed: Annotated[
        int, typer.Option("--seed", help="Seed of initialisation, shuffling, augmentation.")
    ] = TrainConfig.seed,
    epochs: Annotated[
        int, typer.Option("--epochs", min=1, help="Epochs (best kept by val loss).")
    ] = TrainConfig.epochs,
    batch: Annotated[
        int, typer.Option("--batch", min=1, help="Batch size (the seed's 20).")
    ] = TrainConfig.batch,
    device: Annotated[str, typer.Option("--device", help=", ".join(DEVICES) + ".")] = TrainConfig.device,
    no_augment: Annotated[bool, typer.Option("--no-augment", help="No rotations and flips.")] = False,
    arch: Annotated[
        str,
        typer.Option(
            "--arch",
            help="seed-v0: the seed's QualityNet; quality-v1: its p4 form, invariant to quarter turns.",
        ),
    ] = TrainConfig.arch,
    json_out: JsonOpt = False,
) -> None:
    """Train a quality network (Adam 1e-3, cross-entropy), keeping the epoch with the lowest validation loss.

    Writes OUT (weights, architecture, config, the dataset manifest's hash) and
    OUT with suffix .curves.png (loss and accuracy per epoch).
    """
    from mapping import OutputError, atomic_write_bytes
    from quality.dataset import load_split, manifest_sha256, read_manifest
    from quality.model import save_checkpoint
    from quality.train import curves_png, evaluate
    from quality.train import train as train_net

    if out.suffix != ".pt":
        raise OutputError("model output must end in .pt", path=out)
    config = TrainConfig(
        epochs=epochs, batch=batch, seed=seed, device=device, augment=not no_augment, arch=arch
    )
    manifest = read_manifest(data)
    sets = {s: load_split(data, s, manifest) for s in ("train", "val", "test")}
    steps = epochs * -(-len(sets["train"]) // batch)
    with progress_bar(f"training on {len(sets['train'])} fragments", steps) as advance:
        result = train_net(sets["train"], sets["val"], config, on_step=advance)
    metrics = {s: evaluate(result.net, d, device=result.device) for s, d in sets.items() if len(d)}
    save_checkpoint(
        out,
        result.net,
        config=result.config,
        dataset={
            "manifest_sha256": manifest_sha256(data),
            "seed": manifest["seed"],
            "config": manifest["config"],
        },
        dataset_splits={
            s: {k: v for k, v in d.items() if k != "shards"} for s, d in manifest["splits"].items()
        },
        history=result.history,
        best_epoch=result.best_epoch,
        metrics=metrics,
    )
    curves = out.with_suffix(".curves.png")
    atomic_write_bytes(curves, curves_png(result.history, result.best_epoch))
    report = {
        "model": str(out),
        "curves": str(curves),
        "best_epoch": result.best_epoch,
        "device": result.device,
        **{f"{s}_accuracy": m["accuracy"] for s, m in metrics.items()},
        "confusion": {s: m["confusion"] for s, m in metrics.items()},
        "confusion_layout": "rows true [poor, good], columns predicted [poor, good]",
    }
    if json_out:
        emit_json(report)
        return
    accs = "  ".join(f"{s} {m['accuracy']:.3f}" for s, m in metrics.items())
    typer.echo(f"best epoch {result.best_epoch}/{epochs}; accuracy {accs}")
    typer.echo(f"wrote {out} and {curves}")


@app.command()
def score(
    map_path: Annotated[Path, typer.Argument(help="A ROS map YAML, or a PGM/PNG with --resolution.")],
    model: ModelOpt = None,
    heatmap: Annotated[
        Path | None, typer.Option("--heatmap", help="Write the region-quality PNG here.")
    ] = None,
    resolution: ResolutionOpt = None,
    max_cells: MaxCellsOpt = DEFAULT_MAX_CELLS,
    json_out: JsonOpt = False,
) -> None:
    """No-reference quality: mean P(good) over the map's qualifying fragments, and region quality.

    Maps at any resolution are judged at the model's (0.05 m); the region map
    is drawn on the map's own cells (green good, red poor, grey unknown).
    """
    from quality.model import load_model
    from quality.score import score as score_map
    from quality.score import write_heatmap

    if heatmap is not None and heatmap.suffix.lower() != ".png":
        from mapping import OutputError

        raise OutputError("heatmap output must end in .png", path=heatmap)
    m = load_model(model)  # a bad checkpoint fails before the map is read
    grid = load_user_map(map_path, resolution_m=resolution, max_cells=max_cells)
    report = score_map(grid, model=m)
    out = {"map": str(map_path), **report.as_dict(), "model": str(m.path)}
    if heatmap is not None:
        out["heatmap"] = str(write_heatmap(heatmap, grid, report))
    if json_out:
        emit_json(out)
        return
    if report.score is None:
        typer.echo(f"{map_path}: no score: {out['message']}")
    else:
        typer.echo(f"{map_path}: score {report.score:.3f} over {report.fragments} fragments")
    if heatmap is not None:
        typer.echo(f"wrote {heatmap}")
