"""``gridmerge merge``: align two or more maps (given or estimated) and merge them with one rule."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path
from typing import Annotated

import typer

from benchmarks.cli.app import JsonOpt, MaxCellsOpt, ModelOpt, ResolutionOpt, app, emit_json, load_user_map
from mapping import (
    DEFAULT_MAX_CELLS,
    ConfigError,
    MapValueError,
    OutputError,
    Pose2,
    atomic_write_bytes,
    check_writable_dir,
)
from merge import DEFAULT_ESTIMATOR, DEFAULT_METHOD, ESTIMATORS, METHODS, RuleParams, min_confidence_for
from merge.pipeline import CanvasTooLargeError

ESTIMATOR_HELP = (
    f"{' | '.join(ESTIMATORS)}, or a plug-in (module:attribute, file.py:attribute, or a "
    "gridmerge.estimators entry point; see docs/merge.md)."
)
THRESHOLDS = ", ".join(f"{e} {min_confidence_for(e):g}" for e in ESTIMATORS)
MIN_CONFIDENCE_HELP = (
    "Accept an estimated alignment at this confidence or more (refused below it: exit 3). Default: "
    f"the estimator's threshold calibrated on the labelled set ({THRESHOLDS}; a plug-in gets "
    f"{DEFAULT_ESTIMATOR}'s)."
)


@app.command()
def merge(
    maps: Annotated[
        list[Path], typer.Argument(help="Two or more ROS map YAMLs; the first sets the output frame.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Merged map YAML to write (its PGM goes beside it).")],
    method: Annotated[
        str,
        typer.Option(
            "--method",
            help=f"{' | '.join(METHODS)}, a versioned rule id, or a plug-in (module:attribute, "
            "file.py:attribute, or a gridmerge.rules entry point; see docs/merge.md).",
        ),
    ] = DEFAULT_METHOD,
    transform: Annotated[
        Path | None,
        typer.Option(
            "--transform",
            help='JSON {"x", "y", "yaw"} of B in A\'s frame (a list for more maps), or a simulate run.json.',
        ),
    ] = None,
    estimate: Annotated[
        bool,
        typer.Option(
            "--estimate",
            help="Estimate the alignment from the maps: every pair, made consistent; with three or "
            "more maps, one that no pair places is left out with a warning.",
        ),
    ] = False,
    estimator: Annotated[str, typer.Option("--estimator", help=ESTIMATOR_HELP)] = DEFAULT_ESTIMATOR,
    min_confidence: Annotated[
        float | None, typer.Option("--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP)
    ] = None,
    truth: Annotated[
        Path | None,
        typer.Option("--truth", help="True map (YAML), in A's frame or the run.json world; for oracle."),
    ] = None,
    sharpness: Annotated[
        float, typer.Option("--sharpness", help="k of the quality-weight softmax.")
    ] = RuleParams.sharpness,
    occupied_share: Annotated[
        float, typer.Option("--occupied-share", help="Weight share that makes a cell occupied in the vote.")
    ] = RuleParams.occupied_share,
    reject_below: Annotated[
        float, typer.Option("--reject-below", help="Quality under which reject and prune drop a map's cells.")
    ] = RuleParams.reject_below,
    model: ModelOpt = None,
    rrd: Annotated[
        Path | None, typer.Option("--rrd", help="Rerun recording of the inputs and the merge.")
    ] = None,
    resolution: ResolutionOpt = None,
    max_cells: MaxCellsOpt = DEFAULT_MAX_CELLS,
    json_out: JsonOpt = False,
) -> None:
    """Merge maps into OUT.yaml (+ OUT.pgm) in the first map's frame.

    Without --transform or --estimate the maps are placed by their YAML
    origins. With --estimate, two maps whose alignment is below
    --min-confidence are refused with exit code 3 and nothing is written; of
    three or more, a map that no confident, consistent pair places is left out
    with a warning (refused when fewer than two are placed). Inputs of
    different resolutions are resampled to the finest.
    """
    from merge import get_rule, merge_maps, read_transforms
    from merge.align import resolve_estimator
    from merge.pipeline import is_run_document, run_map_to_world

    if len(maps) < 2:
        raise MapValueError(f"merge needs at least two maps, got {len(maps)}")
    if transform is not None and estimate:
        raise ConfigError("give --transform or --estimate, not both")
    if out.suffix.lower() not in (".yaml", ".yml"):
        raise OutputError("the merged map must be a .yaml path", path=out)
    rule = get_rule(method)
    if estimate:
        resolve_estimator(estimator)  # an unknown or broken plug-in is refused before any work
    params = RuleParams(sharpness=sharpness, occupied_share=occupied_share, reject_below=reject_below)
    if rule.quality == "true" and truth is None:
        raise ConfigError(f"merge method {method!r} needs --truth")
    check_writable_dir(out.parent if str(out.parent) else ".")
    if rrd is not None:
        check_writable_dir(rrd.parent if str(rrd.parent) else ".")
    grids = [load_user_map(p, resolution_m=resolution, max_cells=max_cells) for p in maps]
    poses = read_transforms(transform, [str(p) for p in maps]) if transform is not None else None
    truth_grid = (
        load_user_map(truth, resolution_m=resolution, max_cells=max_cells) if truth is not None else None
    )
    truth_pose = Pose2(0.0, 0.0, 0.0)
    if (
        truth_grid is not None
        and transform is not None
        and is_run_document(json.loads(transform.read_text()))
    ):
        # The truth of a simulate run is in the world; A's frame sits at map_to_world_A in it.
        truth_pose = run_map_to_world(transform, [str(maps[0])])[0].inverse()
    # Unique labels for the JSON, even when one file is given twice.
    names = [str(p) if [str(q) for q in maps].count(str(p)) == 1 else f"{p}#{k}" for k, p in enumerate(maps)]
    try:
        result = merge_maps(
            grids,
            rule,
            poses=poses,
            estimate_alignment=estimate,
            estimator=estimator,
            min_confidence=min_confidence,
            truth=truth_grid,
            truth_pose=truth_pose,
            params=params,
            model=model,
            names=names,
            max_cells=max_cells,
        )
    except CanvasTooLargeError as exc:  # the transform file put the maps there: name it
        if transform is None:
            raise
        raise CanvasTooLargeError(exc.message, path=transform) from None
    all_names = names
    if result.placement is not None:  # estimated: the lists below hold the placed maps only
        placed = result.placement.placed
        names, grids = [names[k] for k in placed], [grids[k] for k in placed]
    if any(result.resampled):
        which = ", ".join(n for n, r in zip(names, result.resampled, strict=True) if r)
        warnings.warn(f"resampled to the finest resolution, {result.resolution_m:g} m: {which}", stacklevel=1)
    from mapping import write_map

    write_map(result.grid, out)
    if rrd is not None:
        _record(rrd, names, grids, result)
    summary = {
        "out": str(out),
        "method": result.method,
        "transform": [list(p) for p in result.poses[1:]] if len(result.poses) > 2 else list(result.poses[1]),
        "transforms": [list(p) for p in result.poses],
        "estimated": estimate,
        "estimator": estimator if estimate else None,
        "confidence": result.confidence,
        "alignments": [_alignment_json(a) for a in result.alignments[1:]] if estimate else None,
        "placement": (
            dict(zip(all_names, result.placement.how, strict=True)) if result.placement is not None else None
        ),
        "left_out": [all_names[k] for k in result.placement.left_out] if result.placement is not None else [],
        "input_quality": dict(zip(names, result.input_scores, strict=True)),
        "shares": dict(zip(names, result.shares, strict=True)),
        "resolution_m": result.resolution_m,
        "resampled": [n for n, r in zip(names, result.resampled, strict=True) if r],
        "shape": list(result.grid.shape),
        "origin": list(result.grid.origin),
        **({"rrd": str(rrd)} if rrd is not None else {}),
    }
    if truth_grid is not None:
        summary["psi_vs_truth"] = _psi_vs_truth(truth_grid, truth_pose, result)
    if json_out:
        emit_json(summary)
        return
    typer.echo(f"merged {len(names)} maps with {result.method} into {out} ({result.grid!r})")
    for name, pose, share, q in zip(names, result.poses, result.shares, result.input_scores, strict=True):
        qs = "-" if q is None else f"{q:.3f}"
        typer.echo(
            f"  {name}: pose ({pose.x:.3f}, {pose.y:.3f}, {pose.yaw:.4f}) share {share:.1%} quality {qs}"
        )
    if result.confidence is not None:
        typer.echo(f"  alignment confidence {result.confidence:.3f}")
    if "psi_vs_truth" in summary:
        typer.echo(
            f"  psi vs truth (observed cells) {summary['psi_vs_truth']['masked']['psi_cells']:.4f} cells"
        )


def _alignment_json(al) -> dict:
    keep = ("inlier_ratio", "overlap_share", "ambiguity", "inliers", "conflicts")
    return {"estimator": al.estimator, "confidence": al.confidence, **{k: al.details.get(k) for k in keep}}


def _psi_vs_truth(truth_grid, truth_pose: Pose2, result) -> dict:
    """ψ of the merge against the truth on the output grid, over the observed cells and over all."""
    import numpy as np

    from mapping import resample_onto
    from quality import picture_distance

    t = (
        truth_grid
        if truth_grid.spec == result.grid.spec
        else resample_onto(truth_grid, result.grid.spec, truth_pose)
    )
    observed = np.any([g.known for g in result.aligned], axis=0)
    return {
        "masked": picture_distance(t, result.grid, mask=observed).as_dict(),
        "unmasked": picture_distance(t, result.grid).as_dict(),
    }


def _record(path: Path, names: list[str], grids, result) -> None:
    """Inputs in the output frame (each at its pose), their quality heatmaps, and the merged map.

    Entity paths: ``merge/inputs/<k>`` (input k, placed by its pose),
    ``merge/heatmaps/<k>`` (its CNN region quality, green good, red poor) and
    ``merge/merged``.
    """
    import quality
    from benchmarks.bench.recording import Recorder
    from quality.score import heatmap_rgb

    with Recorder(path, "gridmerge-merge") as rec:
        for k, (name, g, pose) in enumerate(zip(names, grids, result.poses, strict=True)):
            rec.log_grid(f"merge/inputs/{k}", g, pose=pose, static=True, opacity=0.5)
            rec.log_text(f"merge/inputs/{k}/name", f"`{name}`")
            rec.log_rgb(
                f"merge/heatmaps/{k}", heatmap_rgb(g, quality.score(g).region), g, pose=pose, static=True
            )
        rec.log_grid("merge/merged", result.grid, static=True)


@app.command()
def align(
    maps: Annotated[
        list[Path],
        typer.Argument(
            help="Two or more ROS map YAMLs; each after the first is placed in the first's frame."
        ),
    ],
    estimator: Annotated[str, typer.Option("--estimator", help=ESTIMATOR_HELP)] = DEFAULT_ESTIMATOR,
    min_confidence: Annotated[
        float | None, typer.Option("--min-confidence", min=0.0, max=1.0, help=MIN_CONFIDENCE_HELP)
    ] = None,
    overlay: Annotated[
        Path | None,
        typer.Option(
            "--overlay", help="PNG of the maps placed over each other: map 0 grey, the others in colour."
        ),
    ] = None,
    resolution: ResolutionOpt = None,
    max_cells: MaxCellsOpt = DEFAULT_MAX_CELLS,
    json_out: JsonOpt = False,
) -> None:
    """Estimate where each map lies in the first map's frame, with its confidence and its alternatives.

    Every pair of maps is estimated; pairs that break a cycle of three are dropped
    and the rest are optimised together (merge.consistency), as `gridmerge merge
    --estimate` does. Prints each map's transform (x, y in metres, yaw), how it
    was placed and with what confidence, the alternatives of its direct estimate
    against the first map (the sweeps': the clearly different poses ranked after
    it), and every pair. A map that no confident, consistent pair joins is left
    out: it is shown at its direct estimate, and the exit code is 3. The
    overlay is written either way, so that a refusal can be seen.
    """
    from merge import AlignmentRefused
    from merge.align import resolve_estimator
    from merge.consistency import place_consistently
    from merge.pipeline import overlay_rgb

    if len(maps) < 2:
        raise ConfigError(f"align needs at least two maps, got {len(maps)}")
    resolve_estimator(estimator)
    if min_confidence is None:
        min_confidence = min_confidence_for(estimator)
    if overlay is not None:
        check_writable_dir(overlay.parent if str(overlay.parent) else ".")
    grids = [load_user_map(p, resolution_m=resolution, max_cells=max_cells) for p in maps]
    names = [str(p) for p in maps]
    placement = place_consistently(grids, estimator=estimator, min_confidence=min_confidence, names=names)
    direct = {p.j: p.alignment for p in placement.pairs if p.i == 0}
    shown = [placement.poses[k] or direct[k].pose for k in range(len(grids))]
    rows = []
    for k in range(1, len(grids)):
        best = placement.best_pair(k)
        al = best.alignment if best is not None else direct[k]
        rows.append(
            {
                "map": names[k],
                "transform": {"x": shown[k].x, "y": shown[k].y, "yaw": shown[k].yaw},
                "confidence": al.confidence,
                "accepted": placement.poses[k] is not None,
                "how": placement.how[k],
                "alternatives": direct[k].details.get("alternatives", []),
            }
        )
    pairs = [
        {
            "a": names[p.i],
            "b": names[p.j],
            "transform": {"x": p.alignment.pose.x, "y": p.alignment.pose.y, "yaw": p.alignment.pose.yaw},
            "confidence": p.alignment.confidence,
            "status": p.status,
        }
        for p in placement.pairs
    ]
    if overlay is not None:
        import cv2

        ok, png = cv2.imencode(
            ".png", cv2.cvtColor(overlay_rgb(grids, shown, max_cells=max_cells), cv2.COLOR_RGB2BGR)
        )
        if not ok:
            raise OutputError("could not encode the overlay PNG", path=overlay)
        atomic_write_bytes(overlay, png.tobytes())
    if json_out:
        emit_json(
            {
                "reference": names[0],
                "estimator": estimator,
                "min_confidence": min_confidence,
                "maps": rows,
                "pairs": pairs,
            }
        )
    else:
        typer.echo(f"in the frame of {names[0]} ({estimator}, accepting confidence >= {min_confidence:g}):")
        for r in rows:
            t = r["transform"]
            verdict = "accepted" if r["accepted"] else "REFUSED"
            typer.echo(
                f"  {r['map']}: x {t['x']:.3f} m, y {t['y']:.3f} m, yaw {math.degrees(t['yaw']):.2f} deg, "
                f"confidence {r['confidence']:.3f}, {verdict} ({r['how']})"
            )
            for k, alt in enumerate(r["alternatives"], start=1):
                typer.echo(
                    f"      alternative {k}: x {alt['x']:.3f} m, y {alt['y']:.3f} m, "
                    f"yaw {math.degrees(alt['yaw']):.2f} deg, confidence {alt['confidence']:.3f}"
                )
        if len(grids) > 2:
            typer.echo("  pairs:")
            for q in pairs:
                typer.echo(f"    {q['a']} -> {q['b']}: confidence {q['confidence']:.3f}, {q['status']}")
        if overlay is not None:
            typer.echo(f"  overlay: {overlay}")
    refused = [r["map"] for r in rows if not r["accepted"]]
    if refused:
        raise AlignmentRefused(
            f"alignment refused for {', '.join(refused)}: no pair to the placed maps is confident "
            f"(>= {min_confidence:g}) and consistent; give --transform to merge them"
        )
