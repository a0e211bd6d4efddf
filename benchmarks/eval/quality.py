"""The map-quality evaluation report: held-out worlds, rank correlation with ψ, baselines, real maps.

``gridmerge eval quality [--out DIR] [--model M] [--compare M] [--runs-per-level K] [--json]``
simulates held-out maps (world seeds >= 1,000,000, reserved for evaluation
and never used for training) over every world id and the noise levels 0, 0.1,
..., 1, then reports:

1. fragment accuracy of the model against the auto-labels on those maps,
   overall, per noise level and per band of ψ_loc (with the balanced accuracy,
   the mean of the two classes' recalls, since the classes are not even), and
   against labels made *without* the local alignment search (the effect of
   that choice);
2. the Spearman correlation between the map score and ψ against the truth
   (masked to what the map observed, as the labels are; the unmasked figure too);
3. the same correlation for each no-reference baseline (:mod:`quality.baselines`);
4. the score and a heatmap of every map in ``../shared/real_maps``, and how
   its score changes when the map is turned by :data:`TURNS_DEG` (nearest-cell
   resampling, as ``tests/quality/test_score.py`` does; the issue's limit is 0.03).

It writes ``DIR/report.md``, ``DIR/report.json``, a scatter plot of score
against ψ and the heatmaps. With ``--compare``, a second model judges the
same maps (the same labels, ψ and baselines) and the report opens with the
two side by side (:data:`SIDE_BY_SIDE`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

from benchmarks.data.fragments import TRAINING_MAPPER, TRAINING_WORLDS
from benchmarks.data.real_maps import load_real, real_map_paths
from benchmarks.eval.config import QualityEvalConfig
from benchmarks.seeds import EVAL_SEED_MIN
from mapping import (
    OccupancyGrid,
    atomic_write_bytes,
    check_writable_dir,
    turned,
)
from mapping.figures import png_bytes, pyplot
from quality import LabelConfig, label_fragments, load_model, picture_distance, score, write_heatmap
from quality.baselines import BASELINES
from quality.fragments import to_model_resolution
from quality.metrics import balanced_accuracy, l1_distance_to

NOISE_LEVELS = tuple(round(0.1 * i, 1) for i in range(11))
#: Labels without the local alignment search, to show what the search changes.
NO_SEARCH = LabelConfig(max_shift_cells=0, max_turn_deg=0.0)

#: Arbitrary turns (degrees) whose effect on each real map's score is reported.
TURNS_DEG = (17.0, 45.0, 120.0)
#: Upper edges (cells) of the ψ_loc bands whose accuracy is reported; the label threshold is one.
#: Errors far from the threshold are fragments whose label the view cannot show, not near misses.
PSI_BAND_EDGES_CELLS = (0.5, 1.0, LabelConfig().good_psi_cells, 2.0, 3.0, 5.0, 10.0)
#: P(good) histogram bins of the fragments, for the threshold-free figures (:func:`separability`).
P_GOOD_BINS = 100


def held_out_maps(
    runs_per_level: int,
    duration_s: float,
    *,
    mapper: str = TRAINING_MAPPER,
    perfect_localisation: bool = False,
):
    """Yield (record, map on the truth's grid, truth) for every held-out simulation.

    The maps are made as the training maps are (:data:`TRAINING_WORLDS`, ``mapper``), on
    world seeds no training job reaches. ``perfect_localisation``: the levels' scan noise
    without their odometry drift and pose jumps.
    """
    from sim import NoiseProfile, SimConfig, run_simulation

    for w_i, world in enumerate(TRAINING_WORLDS):
        for l_i, level in enumerate(NOISE_LEVELS):
            for k in range(runs_per_level):
                world_seed = EVAL_SEED_MIN + 1000 * w_i + 100 * k + l_i
                cfg = SimConfig(
                    world=world,
                    world_seed=world_seed,
                    robot_count=1,
                    noise_levels=(level,),
                    noise=(NoiseProfile.from_level(level).with_perfect_localisation(),)
                    if perfect_localisation
                    else None,
                    seed=EVAL_SEED_MIN + world_seed,
                    duration_s=duration_s,
                    mapper=mapper,
                )
                result = run_simulation(cfg)
                rec = {"world": world, "world_seed": world_seed, "sim_seed": cfg.seed, "noise_level": level}
                yield rec, result.robots[0].map_world, result.truth


def observed_mask(grid: OccupancyGrid, reach_cells: int) -> np.ndarray:
    """Cells within ``reach_cells`` of a known cell: where the truth is asked about (as in the labels)."""
    return l1_distance_to(grid.known) <= reach_cells


def evaluate_map(models: list, grid: OccupancyGrid, truth: OccupancyGrid) -> list[dict]:
    """Score, ψ, baselines and fragment agreement for one held-out map, one record per model.

    ψ, the baselines and the labels do not depend on the model: they are
    computed once (the labels once per model resolution), so a second model
    costs its scoring only.
    """
    mask = observed_mask(grid, LabelConfig().truth_reach_cells)
    shared = {
        "psi_cells": picture_distance(truth, grid, mask=mask).psi_cells,
        "psi_unmasked_cells": picture_distance(truth, grid).psi_cells,
        "baselines": {name: fn(grid) for name, fn in BASELINES.items()},
    }
    labels: dict[float, tuple] = {}
    records = []
    for model in models:
        report = score(grid, model=model)
        res = model.resolution_m
        if res not in labels:  # the positions, the map's own lattice, depend on the resolution only
            g, t = to_model_resolution(grid, res), to_model_resolution(truth, res)
            labels[res] = (
                label_fragments(g, t, report.positions),
                label_fragments(g, t, report.positions, NO_SEARCH),
            )
        lab, lab_no_search = labels[res]
        p_good = report.fragment_good
        pred = p_good >= 0.5
        records.append(
            {
                "score": report.score,
                "score_own": report.lattice_score,
                "fragments": report.fragments,
                **shared,
                "correct": int((pred == lab.good).sum()),
                "correct_good": int((pred & lab.good).sum()),
                "correct_no_search": int((pred == lab_no_search.good).sum()),
                "good_labels": int(lab.good.sum()),
                "good_labels_no_search": int(lab_no_search.good.sum()),
                "labels_changed_by_search": int((lab.good != lab_no_search.good).sum()),
                **psi_band_counts(lab.psi_local, lab.good, p_good),
                **{
                    f"p_good_hist_{name}": np.histogram(p_good[sel], P_GOOD_BINS, (0.0, 1.0))[0].tolist()
                    for name, sel in (("good", lab.good), ("poor", ~lab.good))
                },
            }
        )
    return records


def confusion(rows: list[dict]) -> list[list[int]]:
    """The fragments' confusion matrix over all held-out maps (rows true, columns predicted: poor, good)."""
    good = sum(r["good_labels"] for r in rows)
    poor = sum(r["fragments"] for r in rows) - good
    correct_good = sum(r["correct_good"] for r in rows)
    correct_poor = sum(r["correct"] for r in rows) - correct_good
    return [[correct_poor, poor - correct_poor], [good - correct_good, correct_good]]


def separability(rows: list[dict]) -> dict:
    """How well P(good) separates the labels whatever the threshold: ROC AUC, and the best balanced accuracy.

    From every map's P(good) histograms (:data:`P_GOOD_BINS` bins), so fragments
    in one bin count as ties. The best balanced accuracy is taken over the bin
    edges on the held-out fragments themselves: a ceiling of what moving the
    0.5 threshold could give, not a threshold to use.

    >>> sep = separability([{"p_good_hist_good": [0, 1, 3], "p_good_hist_poor": [2, 1, 0]}])
    >>> round(sep["auc"], 4), round(sep["best_balanced_accuracy"], 4), sep["best_threshold"]
    (0.9583, 0.875, 0.6666666666666666)
    """
    good = np.sum([r["p_good_hist_good"] for r in rows], axis=0).astype(np.float64)
    poor = np.sum([r["p_good_hist_poor"] for r in rows], axis=0).astype(np.float64)
    if not (good.sum() and poor.sum()):
        return {"auc": None, "best_balanced_accuracy": None, "best_threshold": None}
    below = np.concatenate([[0.0], np.cumsum(poor)[:-1]])  # poor fragments in lower bins
    auc = float((good * (below + 0.5 * poor)).sum() / (good.sum() * poor.sum()))
    # Threshold at the lower edge of bin i: good recall over bins >= i, poor recall over bins < i.
    good_recall = np.cumsum(good[::-1])[::-1] / good.sum()
    balanced = 0.5 * (good_recall + below / poor.sum())
    i = int(np.argmax(balanced))
    return {"auc": auc, "best_balanced_accuracy": float(balanced[i]), "best_threshold": i / len(good)}


_BAND_KEYS = ("psi_band_fragments", "psi_band_correct", "psi_band_p_good_sum")


def psi_band_counts(psi_local: np.ndarray, good: np.ndarray, p_good: np.ndarray) -> dict[str, list]:
    """One map's fragments, correct judgements (P(good) >= 0.5 against ``good``), summed P(good), per band."""
    band = np.searchsorted(PSI_BAND_EDGES_CELLS, psi_local, side="left")  # (lower, upper]
    n = len(PSI_BAND_EDGES_CELLS) + 1
    counts = (
        np.bincount(band, minlength=n),
        np.bincount(band[(p_good >= 0.5) == good], minlength=n),
        np.bincount(band, p_good, n),
    )
    return {key: c.tolist() for key, c in zip(_BAND_KEYS, counts, strict=True)}


def accuracy_by_psi_band(maps: list[dict]) -> list[dict]:
    """Fragments, accuracy and mean P(good) per ψ_loc band, from :func:`psi_band_counts` of every map."""
    n, correct, p_sum = (np.sum([m[k] for m in maps], axis=0) for k in _BAND_KEYS)
    lower = (0.0, *PSI_BAND_EDGES_CELLS)
    upper = (*PSI_BAND_EDGES_CELLS, math.inf)
    return [
        {
            "psi_local_cells": f"({lo:g}, {hi:g}]" if lo else f"[0, {hi:g}]",
            "label": "good" if hi <= LabelConfig().good_psi_cells else "poor",
            "fragments": int(k),
            "accuracy": float(c / k) if k else None,
            "mean_p_good": float(p / k) if k else None,
        }
        for lo, hi, k, c, p in zip(lower, upper, n, correct, p_sum, strict=True)
    ]


def spearman(x, y) -> float:
    return float(spearmanr(np.asarray(x, float), np.asarray(y, float)).statistic)


def scatter_png(rows: list[dict]) -> bytes:
    """Score against ψ of the held-out maps that have a score."""
    rows = [r for r in rows if r["score"] is not None]
    fig, ax = pyplot().subplots(figsize=(6, 4.5))
    sc = ax.scatter(
        [r["psi_cells"] for r in rows],
        [r["score"] for r in rows],
        c=[r["noise_level"] for r in rows],
        cmap="viridis",
    )
    fig.colorbar(sc, label="noise level")
    ax.set_xlabel("ψ against the truth (cells, observed area)")
    ax.set_ylabel("CNN map score")
    ax.set_title("held-out simulated maps")
    fig.tight_layout()
    return png_bytes(fig)


def _fmt(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.3f}"


#: The side-by-side table's figures: (label, the target where the issue set one, how to read it).
SIDE_BY_SIDE: tuple[tuple[str, str, Callable[[dict], float | None]], ...] = (
    ("Spearman(score, ψ observed area)", "<= -0.9", lambda s: s["spearman"]["CNN score"]["psi"]),
    (
        "Spearman(own-lattice score, ψ)",
        "",
        lambda s: s["spearman"]["CNN, own lattice only (the seed's score)"]["psi"],
    ),
    ("the labels' ceiling", "", lambda s: s["label_ceiling"]["psi"]),
    ("balanced fragment accuracy", ">= 0.9", lambda s: s["balanced_accuracy"]),
    ("ROC AUC of P(good)", "", lambda s: s["separability"]["auc"]),
    ("fragment accuracy", "", lambda s: s["fragment_accuracy"]),
    ("mean score, noise-free maps", ">= 0.85", lambda s: s["per_noise_level"]["0.0"]["mean_score"]),
    ("median score, real maps with a YAML", ">= 0.6", lambda s: s["real_map_median_score"]),
    ("largest score change, real map turned", "<= 0.03", lambda s: s["real_map_largest_turn_change"]),
)


def side_by_side(summary: dict) -> list[str]:
    """The markdown table of the report's model beside the compared one (empty without one)."""
    other = summary.get("compared")
    if other is None:
        return []
    lines = [
        "## The two models on the same maps",
        "",
        f"| figure | target | `{summary['architecture']}` ({summary['model']}) "
        f"| `{other['architecture']}` ({other['model']}) |",
        "|---|---|---|---|",
    ]
    for label, target, read in SIDE_BY_SIDE:
        lines.append(f"| {label} | {target} | {_fmt(read(summary))} | {_fmt(read(other))} |")
    return [*lines, "", "The sections below are the first model's; the JSON holds both in full.", ""]


def markdown(summary: dict) -> str:
    s = summary
    lines = [
        "# Map quality without the truth: evaluation",
        "",
        f"Model: `{s['model']}`. Held-out maps: {s['maps']} (world seeds >= {EVAL_SEED_MIN:,}, "
        f"worlds {', '.join(s['worlds'])}, mapper `{s['mapper']}`, noise levels 0-1). "
        f"Command: `{s['command']}`.",
        "",
        *side_by_side(s),
        "## 1. Fragment accuracy on held-out worlds",
        "",
        "| labels | fragments | accuracy |",
        "|---|---|---|",
        f"| with the local alignment search (training labels) | {s['fragments']} "
        f"| {s['fragment_accuracy']:.3f} (balanced {s['balanced_accuracy']:.3f}) |",
        f"| without the search | {s['fragments']} | {s['fragment_accuracy_no_search']:.3f} |",
        "",
        "Whatever the threshold (from P(good) in "
        f"{P_GOOD_BINS} bins): ROC AUC {_fmt(s['separability']['auc'])}; the best balanced accuracy over "
        f"thresholds, on these fragments, {_fmt(s['separability']['best_balanced_accuracy'])} "
        f"(at P(good) >= {_fmt(s['separability']['best_threshold'])}).",
        "",
        f"The local alignment search changes {s['labels_changed_by_search']:.1%} of the labels "
        f"(search: {s['label_config']['max_shift_cells']} cells, {s['label_config']['max_turn_deg']:g}°).",
        "",
        "| noise level | fragments | accuracy | good labels | good labels without the search | mean score |",
        "|---|---|---|---|---|---|",
    ]
    for lv, d in s["per_noise_level"].items():
        lines.append(
            f"| {lv} | {d['fragments']} | {d['accuracy']:.3f} | {d['good_share']:.3f} "
            f"| {d['good_share_no_search']:.3f} | {_fmt(d['mean_score'])} |"
        )
    lines += [
        "",
        "| ψ_loc (cells) | label | fragments | accuracy | mean P(good) |",
        "|---|---|---|---|---|",
    ]
    for b in s["accuracy_by_psi_local"]:
        cells = ["n/a" if b[k] is None else f"{b[k]:.3f}" for k in ("accuracy", "mean_p_good")]
        lines.append(f"| {b['psi_local_cells']} | {b['label']} | {b['fragments']} | {' | '.join(cells)} |")
    lines += [
        "",
        "## 2-3. Spearman correlation with ψ over held-out maps",
        "",
        "| quality estimate | Spearman ρ vs ψ (observed area) | ρ vs ψ (unmasked) |",
        "|---|---|---|",
    ]
    for name, d in s["spearman"].items():
        lines.append(f"| {name} | {d['psi']:+.3f} | {d['psi_unmasked']:+.3f} |")
    c = s["label_ceiling"]
    lines.append(
        f"| the labels' ceiling: each map's share of good labels "
        f"| {c['psi']:+.3f} | {c['psi_unmasked']:+.3f} |"
    )
    lines += [
        "",
        "![score vs psi](score_vs_psi.png)",
        "",
        "## 4. Real maps",
        "",
        "| map | cells | resolution (m) | score | lattice score | fragments | score change turned "
        + " / ".join(f"{d:g}°" for d in TURNS_DEG)
        + " | heatmap |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in s["real_maps"]:
        turns = " / ".join("n/a" if d is None else f"{d:+.3f}" for d in r["turned_score_change"].values())
        lines.append(
            f"| {r['map']} | {r['shape'][1]}x{r['shape'][0]} | {r['resolution_m']:g} | {_fmt(r['score'])} "
            f"| {_fmt(r['lattice_score'])} | {r['fragments']} | {turns} | [png]({r['heatmap']}) |"
        )
    lines += [
        "",
        f"Median score of the maps with a YAML: {_fmt(s['real_map_median_score'])}; the largest score "
        f"change of one turned: {_fmt(s['real_map_largest_turn_change'])}.",
    ]
    return "\n".join(lines) + "\n"


def median_score(real: list[dict]) -> float | None:
    """Median score of the real maps that come with a YAML (the bare images are extra)."""
    scores = [r["score"] for r in real if r["score"] is not None and r["map"].endswith(".yaml")]
    return float(np.median(scores)) if scores else None


def held_out_count(runs_per_level: int) -> int:
    """How many maps :func:`held_out_maps` yields (for a progress bar)."""

    return len(TRAINING_WORLDS) * len(NOISE_LEVELS) * runs_per_level


def run(
    config: QualityEvalConfig,
    out: Path,
    *,
    model_path: Path | None = None,
    compare_path: Path | None = None,
    command: str = "gridmerge eval quality",
    progress: Callable[[int], None] | None = None,
) -> dict:
    """Write the report into ``out`` and return its summary; ``progress(1)`` after every map.

    With ``compare_path``, a second model judges the same held-out and real maps:
    its summary is ``summary["compared"]`` (heatmaps in ``out/heatmaps-compared``),
    and the report opens with the two side by side.
    """
    out = check_writable_dir(out)
    models = [load_model(model_path)] + ([load_model(compare_path)] if compare_path is not None else [])
    rows: list[list[dict]] = [[] for _ in models]
    for rec, grid, truth in held_out_maps(config.runs_per_level, config.duration_s):
        for model_rows, record in zip(rows, evaluate_map(models, grid, truth), strict=True):
            model_rows.append({**rec, **record})
        if progress:
            progress(1)
    summary = summarise(models[0], rows[0], out, "heatmaps", command)
    atomic_write_bytes(out / "score_vs_psi.png", scatter_png(rows[0]))
    if compare_path is not None:
        compared = summarise(models[1], rows[1], out, "heatmaps-compared", command)
        summary["compared"] = {k: v for k, v in compared.items() if k != "held_out"}
    atomic_write_bytes(out / "report.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "report.md", markdown(summary).encode())
    return summary


def summarise(model, rows: list[dict], out: Path, heatmaps: str, command: str) -> dict:
    """One model's figures over its held-out rows, and its real-map table (heatmaps in ``out/heatmaps``)."""
    scored = [r for r in rows if r["score"] is not None and r["score_own"] is not None]
    n_frag = sum(r["fragments"] for r in rows)
    per_level = {}
    for lv in NOISE_LEVELS:
        sel = [r for r in rows if r["noise_level"] == lv]
        f = sum(r["fragments"] for r in sel)
        scores = [r["score"] for r in sel if r["score"] is not None]
        per_level[f"{lv:.1f}"] = {
            "fragments": f,
            "mean_score": float(np.mean(scores)) if scores else None,
            "accuracy": sum(r["correct"] for r in sel) / max(f, 1),
            "good_share": sum(r["good_labels"] for r in sel) / max(f, 1),
            "good_share_no_search": sum(r["good_labels_no_search"] for r in sel) / max(f, 1),
        }
    psi = [r["psi_cells"] for r in scored]
    psi_u = [r["psi_unmasked_cells"] for r in scored]
    corr = {"CNN score": {"psi": spearman([r["score"] for r in scored], psi)}}
    corr["CNN score"]["psi_unmasked"] = spearman([r["score"] for r in scored], psi_u)
    own = [r["score_own"] for r in scored]
    corr["CNN, own lattice only (the seed's score)"] = {
        "psi": spearman(own, psi),
        "psi_unmasked": spearman(own, psi_u),
    }
    for name in BASELINES:
        vals = [r["baselines"][name] for r in scored]
        corr[name] = {"psi": spearman(vals, psi), "psi_unmasked": spearman(vals, psi_u)}
    # What a perfect classifier of the labels would reach: each map's share of good labels.
    share = [r["good_labels"] / r["fragments"] for r in scored]  # scored maps have own fragments
    ceiling = {"psi": spearman(share, psi), "psi_unmasked": spearman(share, psi_u)}
    real = real_map_table(model, out, heatmaps)
    return {
        "model": str(model.path),
        "architecture": model.meta.get("architecture", {}).get("name"),
        "command": command,
        "maps": len(rows),
        "worlds": sorted({r["world"] for r in rows}),
        "mapper": TRAINING_MAPPER,
        "fragments": n_frag,
        "fragment_accuracy": sum(r["correct"] for r in rows) / max(n_frag, 1),
        "balanced_accuracy": balanced_accuracy(confusion(rows)),
        "separability": separability(rows),
        "fragment_accuracy_no_search": sum(r["correct_no_search"] for r in rows) / max(n_frag, 1),
        "labels_changed_by_search": sum(r["labels_changed_by_search"] for r in rows) / max(n_frag, 1),
        "per_noise_level": per_level,
        "accuracy_by_psi_local": accuracy_by_psi_band(rows),
        "spearman": corr,
        "label_ceiling": ceiling,
        "cnn_beats_every_baseline": all(
            abs(corr["CNN score"]["psi"]) > abs(d["psi"]) for k, d in corr.items() if not k.startswith("CNN")
        ),
        "label_config": asdict(LabelConfig()),
        "real_maps": real,
        "real_map_median_score": median_score(real),
        "real_map_largest_turn_change": largest_turn_change(real),
        "held_out": rows,
    }


def real_map_table(model, out: Path, heatmaps: str) -> list[dict]:
    """Every real map's score, lattice score and turned-score changes; its heatmap in ``out/heatmaps``."""
    real = []
    for name, path in real_map_paths():
        grid = load_real(name, path)
        rep = score(grid, model=model)
        heat = out / heatmaps / (name.replace("/", "__").rsplit(".", 1)[0] + ".png")
        write_heatmap(heat, grid, rep)
        changes = {}
        for deg in TURNS_DEG:
            turned_score = score(turned(grid, math.radians(deg)), model=model).score
            ok = rep.score is not None and turned_score is not None
            changes[f"{deg:g}"] = turned_score - rep.score if ok else None
        real.append(
            {
                "map": name,
                "shape": list(grid.shape),
                "resolution_m": grid.resolution_m,
                "score": rep.score,
                "lattice_score": rep.lattice_score,
                "fragments": rep.fragments,
                "turned_score_change": changes,
                "heatmap": str(heat.relative_to(out)),
            }
        )
    return real


def largest_turn_change(real: list[dict]) -> float | None:
    """The largest score change of a real map with a YAML over :data:`TURNS_DEG` (the issue's 0.03)."""
    changes = [
        abs(d)
        for r in real
        if r["map"].endswith(".yaml")
        for d in r["turned_score_change"].values()
        if d is not None
    ]
    return max(changes) if changes else None
