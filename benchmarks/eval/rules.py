"""``gridmerge eval rules``: how much any merge rule could gain over ``max``, on training-side seeds.

The benchmark's scenarios with true poses are replayed on seeds below
``EVAL_SEED_MIN`` (never its own trials), and every built-in rule is judged
by the benchmark's masked ψ beside two references that know the truth:

* ``choice``: where two or more maps know a cell, the reading whose class the
  truth has, if any map has it (``max``'s otherwise). This is what a perfect
  judge of which map to believe, cell by cell, achieves: the reach of every
  rule that chooses among the inputs' readings, whatever its weights.
* ``drop``: ``choice``, with every reading that no map gets right made
  unknown, also where one map alone knows the cell. This is the reach of a rule
  that can also tell a wrong reading when there is nothing to compare it with.

The weighted vote is also run over a grid of its two parameters, with the
network's quality and with the true one (``oracle``), and ``prune`` over a
range of thresholds, so that their defaults can be tuned here rather than on
the benchmark's seeds.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from benchmarks.bench.executors import run_all
from benchmarks.bench.scenarios import TrialSpec, expand, get_preset
from benchmarks.bench.trial import simulate
from benchmarks.eval.config import RULE_PRUNE_GRID, RULE_SHARE_GRID, RULE_SHARPNESS_GRID, RuleStudyConfig
from mapping import OccupancyGrid, atomic_write_bytes, check_writable_dir
from merge import METHODS, RuleParams, get_rule, merge_maps, region_qualities
from merge.rules import DEFAULT_PARAMS
from quality.metrics import picture_distance

REFERENCES = ("choice", "drop")
#: The weighted vote's parameter grid, each point run with the network's and with the true quality.
GRID = tuple(RuleParams(sharpness=k, occupied_share=s) for k in RULE_SHARPNESS_GRID for s in RULE_SHARE_GRID)
#: prune at each of its thresholds, the other parameters at their defaults.
PRUNE_GRID = tuple(RuleParams(reject_below=t) for t in RULE_PRUNE_GRID)


def _classes(logodds: np.ndarray, known: np.ndarray) -> np.ndarray:
    """+1 occupied, -1 free, 0 unknown, per map and cell."""
    return np.where(known, np.sign(logodds), 0).astype(np.int8)


def truth_choice(grids: list[OccupancyGrid], truth: OccupancyGrid, *, drop: bool = False) -> OccupancyGrid:
    """The ``choice`` reference (``drop``: the ``drop`` one) of ``grids`` on ``truth``'s grid.

    Of the readings with the truth's class, the most confident is kept. Where
    the truth itself is unknown there is nothing to judge by, and ``max`` stays.

    >>> t = OccupancyGrid.from_trinary(np.array([[100, 0, 0]]), 0.1)
    >>> a = OccupancyGrid.from_trinary(np.array([[0, 100, 100]]), 0.1)
    >>> b = OccupancyGrid.from_trinary(np.array([[100, 0, -1]]), 0.1)
    >>> truth_choice([a, b], t).trinary().tolist(), truth_choice([a, b], t, drop=True).trinary().tolist()
    ([[100, 0, 100]], [[100, 0, -1]])
    """
    known = np.stack([g.known for g in grids])
    logodds = np.where(known, np.stack([g.logodds for g in grids]), np.float32(0))
    fallback = merge_maps(grids, "max").grid.logodds
    truth_class = _classes(truth.logodds, truth.known)
    right = (_classes(logodds, known) == truth_class[None]) & (truth_class[None] != 0)
    best = np.take_along_axis(logodds, np.where(right, np.abs(logodds), -1).argmax(0)[None], 0)[0]
    judged = right.any(0) if drop else right.any(0) & (known.sum(0) >= 2)
    out = np.where(judged, best, fallback)
    if drop:
        out = np.where(~right.any(0) & (truth_class != 0), np.float32(0), out)
    return OccupancyGrid(out.astype(np.float32), truth.resolution_m, truth.origin)


def specs(config: RuleStudyConfig) -> list[TrialSpec]:
    """The study's trials: the quick preset's scenarios on training-side seeds."""
    quick = get_preset("quick")
    preset = replace(quick, trials_per_world=config.trials_per_world, duration_s=config.duration_s)
    return expand(preset, master_seed=config.seed, scenarios=config.scenarios, training=True)


def _grid_key(source: str, params: RuleParams) -> str:
    return f"{source}/k={params.sharpness:g}/share={params.occupied_share:g}"


def _prune_key(params: RuleParams) -> str:
    return f"prune/below={params.reject_below:g}"


def _best(grid: dict[str, dict[str, float]], prefix: str) -> str:
    """The point under ``prefix`` with the largest mean gain over the scenarios (ties: the larger key)."""
    points = [k for k in grid if k.startswith(prefix)]
    return max(points, key=lambda k: (float(np.mean(list(grid[k].values()))), k))


def run_trial(spec: TrialSpec) -> dict:
    """One trial's masked ψ (cells) for every rule, reference and grid point."""
    sim = simulate(spec)
    truth, inputs = sim.truth, [r.map_world for r in sim.robots]
    observed = np.logical_or.reduce([g.known for g in inputs])
    judged = {
        "estimated": region_qualities(inputs, "estimated"),
        "true": region_qualities(inputs, "true", truth=truth),
    }

    def psi(grid: OccupancyGrid) -> float:
        return picture_distance(truth, grid, mask=observed).psi_cells

    def merged(method: str, params: RuleParams = DEFAULT_PARAMS) -> OccupancyGrid:
        source = get_rule(method).quality
        quality = None if source is None else judged[source]
        return merge_maps(inputs, method, quality=quality, params=params).grid

    row = {
        "scenario": spec.scenario,
        "world": spec.world,
        "seed": spec.seed,
        "noise_levels": list(spec.noise_levels),
        "psi": {m: psi(merged(m)) for m in METHODS},
    }
    row["psi"]["choice"] = psi(truth_choice(inputs, truth))
    row["psi"]["drop"] = psi(truth_choice(inputs, truth, drop=True))
    for params in GRID:
        for method, source in (("weighted", "estimated"), ("oracle", "true")):
            row["psi"][_grid_key(source, params)] = psi(merged(method, params))
    for params in PRUNE_GRID:
        row["psi"][_prune_key(params)] = psi(merged("prune", params))
    return row


def gain(rows: list[dict], name: str) -> tuple[float, float | None]:
    """Mean ψ of ``name`` below ``max``'s over ``rows``, as a share of ``max``'s (positive: better).

    Returns the gain and its standard error over the trials (of the paired
    differences; None for a single trial), which says how much of a
    difference between rules is luck.
    """
    base = np.array([r["psi"]["max"] for r in rows])
    diff = base - np.array([r["psi"][name] for r in rows])
    if len(diff) < 2:
        return float(diff.mean() / base.mean()), None
    return float(diff.mean() / base.mean()), float(diff.std(ddof=1) / np.sqrt(len(diff)) / base.mean())


def summarise(rows: list[dict], scenarios: tuple[str, ...]) -> dict:
    per = {s: [r for r in rows if r["scenario"] == s] for s in scenarios}
    names = (*METHODS, *REFERENCES)
    table = {}
    for s, rs in per.items():
        gains = {m: gain(rs, m) for m in names}
        table[s] = {
            "trials": len(rs),
            "mean_psi": {m: float(np.mean([r["psi"][m] for r in rs])) for m in names},
            "gain_vs_max": {m: g for m, (g, _) in gains.items()},
            "gain_se": {m: se for m, (_, se) in gains.items()},
        }
    keys = [_grid_key(source, p) for source in ("estimated", "true") for p in GRID]
    keys += [_prune_key(p) for p in PRUNE_GRID]
    grid = {key: {s: gain(rs, key)[0] for s, rs in per.items()} for key in keys}
    return {
        "scenarios": table,
        "grid": grid,
        "best_weighted": _best(grid, "estimated/"),
        "best_prune": _best(grid, "prune/"),
    }


def run(config: RuleStudyConfig, out_dir: Path, *, progress: Callable[[], None] | None = None) -> dict:
    """Run the study; writes OUT/rule_study.md and OUT/rule_study.json (every trial's ψ)."""
    out = check_writable_dir(out_dir)
    rows = []
    for _, row in run_all(run_trial, specs(config), workers=config.workers):
        rows.append(row)
        if progress is not None:
            progress()
    rows.sort(key=lambda r: (config.scenarios.index(r["scenario"]), r["world"], r["seed"]))
    summary = {
        "config": asdict(config),
        "command": config.command(),
        "defaults": asdict(DEFAULT_PARAMS),
        **summarise(rows, config.scenarios),
        "rows": rows,
    }
    atomic_write_bytes(out / "rule_study.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "rule_study.md", markdown(summary).encode())
    return summary


def _pct(v: float) -> str:
    return f"{100 * v:+.1f} %"


def _se(v: float | None) -> str:
    return "n/a" if v is None else f"{100 * v:.1f}"


def markdown(summary: dict) -> str:
    names = (*METHODS, *REFERENCES)
    lines = [
        "# What a merge rule could gain over max (training-side seeds)",
        "",
        f"Command: `{summary['command']}`. Masked ψ in cells, as the benchmark judges; "
        "a gain is the mean ψ below max's, as a share of it, ± its standard error over the trials.",
        "`choice` and `drop` know the truth (see `benchmarks/eval/rules.py`).",
        "",
        "| scenario | trials | " + " | ".join(names) + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    for s, t in summary["scenarios"].items():
        cells = [
            f"{t['mean_psi'][m]:.3f} ({_pct(t['gain_vs_max'][m])} ± {_se(t['gain_se'][m])})"
            if m != "max"
            else f"{t['mean_psi'][m]:.3f}"
            for m in names
        ]
        lines.append(f"| {s} | {t['trials']} | " + " | ".join(cells) + " |")
    scenarios = list(summary["scenarios"])
    lines += [
        "",
        "## The weighted vote's parameters and prune's threshold (gain over max)",
        "",
        f"Defaults: k = {summary['defaults']['sharpness']:g}, "
        f"share = {summary['defaults']['occupied_share']:g}. "
        f"Best mean gain with the network's quality: `{summary['best_weighted']}`; "
        f"prune at its default {summary['defaults']['reject_below']:g}, best: `{summary['best_prune']}`.",
        "",
        "| quality / k / occupied share, or prune / threshold | " + " | ".join(scenarios) + " |",
        "|---|" + "---:|" * len(scenarios),
    ]
    for key, gains in summary["grid"].items():
        lines.append(f"| {key} | " + " | ".join(_pct(gains[s]) for s in scenarios) + " |")
    return "\n".join(lines) + "\n"
