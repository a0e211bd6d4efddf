"""One benchmark trial: simulate, score, merge with every rule, judge against the truth.

The inputs of every rule are the robots' maps warped onto the truth's grid
with their true transforms or, for a trial of an estimator, with the
transforms it estimates from the maps (as ``gridmerge merge --estimate`` does:
every pair estimated, made consistent, robot 0's true transform anchoring the
team, as any one known pose would). Every merge and every input is judged by ψ
against the truth *masked to the cells that at least one input observed,
every input placed by its true transform*, whether it was merged or not, so
that unexplored space does not swamp the differences between rules and every
estimator is judged on the same cells; the unmasked ψ, ω and ``coverage`` (the
share of the truth's free cells the merge knows) are recorded too, and for an
estimator's trial the same rule's ψ with the true transforms.

A map that the estimator cannot place is left out of the merge; with none
placed but robot 0, every rule's output is robot 0's map alone, which is what
a careful system does. The row says which maps were placed, each one's
confidence and error, and whether a merge happened, so a refusal can never pass
for a good merge: its mask still holds every robot's cells, and its coverage
is one robot's.
"""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import numpy as np

import quality
from benchmarks.bench.placement import alignment_errors, local_placement
from benchmarks.bench.scenarios import TrialSpec
from mapping import OccupancyGrid, Pose2, atomic_write_bytes, resample_onto
from merge import METHODS, RegionQuality, get_rule, merge_maps, place_consistently, region_qualities
from quality.metrics import acceptance_index, picture_distance
from quality.model import load_model
from quality.score import heatmap_rgb
from sim import SimConfig, run_simulation

#: The benchmark's columns of alignment, for a trial with true transforms.
TRUE_ALIGNMENT = {
    "estimator": "true",
    "merged": "1",
    "placed": "",
    "align_confidence": "",
    "align_error_m": "",
    "align_error_deg": "",
}


def _placed_inputs(sim, estimator: str) -> tuple[list[OccupancyGrid], dict]:
    """The maps an estimator places, on the truth's grid, and the row's alignment columns.

    The maps are placed as ``gridmerge merge --estimate`` places them
    (:func:`merge.place_consistently`); robot 0's true transform anchors the
    team. Each other map's error is taken against where its SLAM map truly
    lies where it overlaps the others (:func:`benchmarks.bench.placement.local_placement`),
    at the centroid of its walls.
    """
    own = [r.map for r in sim.robots]
    placement = place_consistently(own, estimator=estimator, names=[r.name for r in sim.robots])
    known = [r.map_world.known for r in sim.robots]
    fits = [
        local_placement(
            r, known[k] & np.logical_or.reduce([m for j, m in enumerate(known) if j != k]), sim.truth
        )
        for k, r in enumerate(sim.robots)
    ]
    confidences, err_m, err_deg = [], [], []
    for k in range(1, len(own)):
        best = placement.best_pair(k)
        pairs = [p.alignment.confidence for p in placement.pairs if k in (p.i, p.j)]
        confidences.append(best.alignment.confidence if best is not None else max(pairs, default=0.0))
        pose = placement.poses[k]
        m, rad = (
            alignment_errors(own[k], pose, fits[0].inverse().compose(fits[k]))
            if pose is not None
            else (math.nan, math.nan)
        )
        err_m.append(m)
        err_deg.append(math.degrees(rad))
    columns = {
        "estimator": estimator,
        "merged": str(int(len(placement.placed) >= 2)),
        "placed": ";".join(str(int(p is not None)) for p in placement.poses),
        "align_confidence": ";".join(f"{c:.4f}" for c in confidences),
        "align_error_m": ";".join(f"{v:.4f}" for v in err_m),
        "align_error_deg": ";".join(f"{v:.3f}" for v in err_deg),
    }
    anchor = sim.robots[0].map_to_world
    inputs = [
        resample_onto(own[k], sim.truth.spec, anchor.compose(placement.poses[k]))
        for k in placement.order
        if placement.poses[k] is not None
    ]
    return inputs, columns


def _merge_all(
    inputs: list[OccupancyGrid], truth: OccupancyGrid, methods, model: str | None = None
) -> tuple[dict, list]:
    """Every rule's merge of ``inputs`` (each map judged once, by the CNN ``model`` and by the truth)."""
    net = load_model(model)
    reports = [quality.score(g, model=net) for g in inputs]
    judged = {
        "estimated": RegionQuality([r.region for r in reports], [r.score for r in reports]),
        "true": region_qualities(inputs, "true", truth=truth),
    }
    merged = {}
    for method in methods:
        t1 = time.perf_counter()
        if len(inputs) == 1:
            grid = inputs[0]
        else:
            source = get_rule(method).quality
            grid = merge_maps(inputs, method, quality=None if source is None else judged[source]).grid
        merged[method] = (grid, time.perf_counter() - t1)
    return merged, reports


def trial_columns(spec: TrialSpec) -> dict:
    """The columns that name a trial."""
    return {
        "trial": spec.key,
        "index": spec.index,
        "scenario": spec.scenario,
        "world": spec.world,
        "world_seed": spec.world_seed,
        "seed": spec.seed,
        "noise_levels": ";".join(f"{v:g}" for v in spec.noise_levels),
    }


def judge(truth: OccupancyGrid, grid: OccupancyGrid, observed: np.ndarray) -> dict:
    """A merge (on the truth's grid) against the truth: ψ over ``observed`` and over all, ω, coverage."""
    masked = picture_distance(truth, grid, mask=observed)
    full = picture_distance(truth, grid)
    free = truth.free
    return {
        "psi_masked_cells": repr(masked.psi_cells),
        "psi_masked_m": repr(masked.psi_m),
        "psi_cells": repr(full.psi_cells),
        "psi_m": repr(full.psi_m),
        "omega": repr(acceptance_index(truth, grid)),
        "coverage": repr(float((grid.known & free).sum() / max(1, int(free.sum())))),
    }


def simulate(spec: TrialSpec):
    """The trial's simulation (the same for every estimator of it)."""
    return run_simulation(
        SimConfig(
            world=spec.world,
            world_seed=spec.world_seed,
            robot_count=len(spec.noise_levels),
            noise_levels=spec.noise_levels,
            seed=spec.seed,
            duration_s=spec.duration_s,
            mapper=spec.mapper,
        )
    )


def run_trial(spec: TrialSpec) -> list[dict]:
    """The trial's rows, one per merge rule (see :data:`benchmarks.bench.results.COLUMNS`)."""
    t0 = time.perf_counter()
    sim = simulate(spec)
    truth = sim.truth
    methods = (*METHODS, *spec.options.get("methods", ()))
    true_inputs = [r.map_world for r in sim.robots]
    if spec.estimator is None:
        inputs, alignment = true_inputs, TRUE_ALIGNMENT
    else:
        inputs, alignment = _placed_inputs(sim, spec.estimator)
    model = spec.options.get("model")
    merged, reports = _merge_all(inputs, truth, methods, model)
    # The mask of every estimator alike: what the robots observed, each placed where it truly was.
    observed = np.logical_or.reduce([g.known for g in true_inputs])
    with_true = merged if spec.estimator is None else _merge_all(true_inputs, truth, methods, model)[0]
    input_psi = [picture_distance(truth, g, mask=observed).psi_cells for g in inputs]
    t_common = time.perf_counter() - t0 - sum(t for _, t in merged.values())

    rows = []
    for method in methods:
        grid, t_merge = merged[method]
        rows.append(
            {
                **trial_columns(spec),
                "method": method,
                **judge(truth, grid, observed),
                "psi_true_poses_masked_cells": repr(
                    picture_distance(truth, with_true[method][0], mask=observed).psi_cells
                ),
                **alignment,
                "input_psi_masked_cells": ";".join(repr(v) for v in input_psi),
                "input_quality": ";".join("" if r.score is None else repr(r.score) for r in reports),
                "time_s": f"{t_common + t_merge:.3f}",
            }
        )
    snapshot = spec.options.get("snapshot")
    if snapshot:
        grids = {m: g for m, (g, _) in merged.items()}
        save_snapshot(Path(snapshot), spec, truth, inputs, reports, grids, rows)
    return rows


def save_snapshot(path: Path, spec: TrialSpec, truth, inputs, reports, merged, rows) -> None:
    """What the recording shows of a trial, as one ``.npz`` (written atomically)."""
    arrays = {
        "truth": truth.logodds,
        "resolution_m": np.float64(truth.resolution_m),
        "origin": np.array(truth.origin, np.float64),
        "key": np.array(spec.key),
        "noise_levels": np.array(spec.noise_levels, np.float64),
        "methods": np.array(list(merged)),
        "psi": np.array([float(r["psi_masked_cells"]) for r in rows]),
    }
    for i, (g, rep) in enumerate(zip(inputs, reports, strict=True)):
        arrays[f"input_{i}"] = g.logodds
        arrays[f"heatmap_{i}"] = heatmap_rgb(g, rep.region)
    for m, g in merged.items():
        arrays[f"merged_{m}"] = g.logodds
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def load_snapshot(path: Path) -> dict:
    """A trial snapshot as grids and arrays (see :func:`save_snapshot`)."""
    with np.load(path) as z:
        res, origin = float(z["resolution_m"]), Pose2(*z["origin"].tolist())
        n = sum(1 for k in z.files if k.startswith("input_"))
        grid = lambda a: OccupancyGrid(a, res, origin)  # noqa: E731
        return {
            "key": str(z["key"]),
            "noise_levels": z["noise_levels"].tolist(),
            "truth": grid(z["truth"]),
            "inputs": [grid(z[f"input_{i}"]) for i in range(n)],
            "heatmaps": [z[f"heatmap_{i}"] for i in range(n)],
            "merged": {str(m): grid(z[f"merged_{m}"]) for m in z["methods"]},
            "psi": dict(zip((str(m) for m in z["methods"]), z["psi"].tolist(), strict=True)),
        }
