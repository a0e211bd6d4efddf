"""One benchmark trial: simulate, score, merge with every rule, judge against the truth.

The inputs of every rule are the robots' maps warped onto the truth's grid
with their true transforms (or, with ``estimate``, with the transforms
estimated from the maps: robot 0's true transform anchors the team, as it
would be anchored by any one known pose). Every merge and every input is judged
by ψ against the truth *masked to the cells that at least one input observed,
every input placed by its true transform*, whether it was merged or not, so
that unexplored space does not swamp the differences between rules and every
estimator is judged on the same cells; the unmasked ψ, ω and ``coverage`` (the
share of the truth's free cells the merge knows) are recorded too.

With an estimated alignment that is refused (low confidence), the team is not
merged: every rule's output is robot 0's map alone, which is what a careful
system does. The row says so (``merged``), with each alignment's confidence and
its error against the true relative pose, so a refusal can never pass for a
good merge: its mask still holds every robot's cells, and its coverage is one robot's.
"""

from __future__ import annotations

import io
import math
import time
from pathlib import Path

import numpy as np

import quality
from benchmarks.bench.scenarios import TrialSpec
from mapping import OccupancyGrid, Pose2, atomic_write_bytes, resample_onto
from merge import (
    DEFAULT_ESTIMATOR,
    DEFAULT_MIN_CONFIDENCE,
    METHODS,
    RegionQuality,
    estimate_poses,
    get_rule,
    merge_maps,
    region_qualities,
)
from quality.metrics import acceptance_index, picture_distance
from quality.score import heatmap_rgb
from sim import SimConfig, run_simulation

#: The benchmark's columns of alignment, for a trial with true transforms.
TRUE_ALIGNMENT = {
    "estimator": "true",
    "merged": "1",
    "align_confidence": "",
    "align_error_m": "",
    "align_error_deg": "",
}


def _inputs(sim, estimate: bool, estimator: str = DEFAULT_ESTIMATOR) -> tuple[list[OccupancyGrid], dict]:
    """The robot maps on the truth's grid, and the row's alignment columns.

    With ``estimate``, every map after the first is aligned (none refused on
    the way, so each gets its confidence and error), and the team is merged
    only when every alignment reaches :data:`merge.DEFAULT_MIN_CONFIDENCE`.
    """
    if not estimate:
        return [r.map_world for r in sim.robots], TRUE_ALIGNMENT
    own = [r.map for r in sim.robots]
    rel, alignments = estimate_poses(
        own, estimator=estimator, min_confidence=0.0, names=[r.name for r in sim.robots]
    )
    anchor = sim.robots[0].map_to_world
    errors = [
        anchor.inverse().compose(r.map_to_world).inverse().compose(p)
        for r, p in zip(sim.robots[1:], rel[1:], strict=True)
    ]
    confidences = [al.confidence for al in alignments[1:]]
    merged = all(c >= DEFAULT_MIN_CONFIDENCE for c in confidences)
    columns = {
        "estimator": estimator,
        "merged": str(int(merged)),
        "align_confidence": ";".join(f"{c:.4f}" for c in confidences),
        "align_error_m": ";".join(f"{math.hypot(e.x, e.y):.4f}" for e in errors),
        "align_error_deg": ";".join(f"{abs(math.degrees(e.yaw)):.3f}" for e in errors),
    }
    if not merged:
        return [sim.robots[0].map_world], columns
    return [
        resample_onto(g, sim.truth.spec, anchor.compose(p)) for g, p in zip(own, rel, strict=True)
    ], columns


def run_trial(spec: TrialSpec) -> list[dict]:
    """The trial's rows, one per merge rule (see :data:`benchmarks.bench.results.COLUMNS`)."""
    t0 = time.perf_counter()
    sim = run_simulation(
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
    truth = sim.truth
    inputs, alignment = _inputs(
        sim, bool(spec.options.get("estimate")), spec.options.get("estimator", DEFAULT_ESTIMATOR)
    )
    # Every map is judged once, by the CNN and by the truth, and each rule takes what it uses.
    reports = [quality.score(g) for g in inputs]
    judged = {
        "estimated": RegionQuality([r.region for r in reports], [r.score for r in reports]),
        "true": region_qualities(inputs, "true", truth=truth),
    }
    # The mask of every estimator alike: what the robots observed, each placed where it truly was.
    observed = np.logical_or.reduce([r.map_world.known for r in sim.robots])
    truth_free = truth.free
    input_psi = [picture_distance(truth, g, mask=observed).psi_cells for g in inputs]
    t_common = time.perf_counter() - t0

    rows, merged = [], {}
    for method in METHODS:
        t1 = time.perf_counter()
        if len(inputs) == 1:
            grid = inputs[0]
        else:
            source = get_rule(method).quality
            grid = merge_maps(inputs, method, quality=None if source is None else judged[source]).grid
        masked = picture_distance(truth, grid, mask=observed)
        full = picture_distance(truth, grid)
        merged[method] = grid
        rows.append(
            {
                "trial": spec.key,
                "index": spec.index,
                "scenario": spec.scenario,
                "world": spec.world,
                "world_seed": spec.world_seed,
                "seed": spec.seed,
                "noise_levels": ";".join(f"{v:g}" for v in spec.noise_levels),
                "method": method,
                "psi_masked_cells": repr(masked.psi_cells),
                "psi_masked_m": repr(masked.psi_m),
                "psi_cells": repr(full.psi_cells),
                "psi_m": repr(full.psi_m),
                "omega": repr(acceptance_index(truth, grid)),
                "coverage": repr(float((grid.known & truth_free).sum() / max(1, int(truth_free.sum())))),
                **alignment,
                "input_psi_masked_cells": ";".join(repr(v) for v in input_psi),
                "input_quality": ";".join("" if r.score is None else repr(r.score) for r in reports),
                "time_s": f"{t_common + time.perf_counter() - t1:.3f}",
            }
        )
    snapshot = spec.options.get("snapshot")
    if snapshot:
        save_snapshot(Path(snapshot), spec, truth, inputs, reports, merged, rows)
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
